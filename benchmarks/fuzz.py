"""Fuzz the command line with hypothesis: problem-file values, current tables, option strings.

Every example runs one ``camless`` command in-process (typer's CliRunner) under a limit of 60 s of
CPU time (and 600 s of wall time, for an example blocked without computing) and records its exit
code. The contract (README, camless.errors): every input ends with a documented
code (0, 2, 3, 4, 5) and one message, never exit 1 (a traceback) and never a hang.

* problems: the valid base tests/bad_inputs/valid.toml with one to three values replaced (numbers
  with any unit, junk text, booleans, lists, tables, huge and tiny magnitudes, gas traces, [ocp]
  counts), then ``simulate --command valid.csv`` (one exact run) in 4 of 20 examples, the tuned
  step command (``simulate`` alone) in 1, ``calibrate`` in 1 and the load path alone
  (``optimise`` with its solve stubbed, below) in the other 14;
* tables: current tables (headers, units, rows of numbers and junk, at and beyond i_max) for
  ``simulate --command``;
* options: ``--rpm`` and ``--supply-pressure`` strings for ``simulate --command valid.csv``, and
  the optimiser's options (``--sample``, ``--seat-velocity``, ``--buffer-velocity``,
  ``--intervals``) for ``optimise`` with its solve replaced by a stub (exit 99: the options were
  accepted), so that no NLP is solved.

The result figures (lift.png) are replaced by empty files: drawing them is not what is fuzzed.

Run by hand, not in the test suite (it takes 20-60 min on 2 shared cores):

    PYTHONPATH=src python benchmarks/fuzz.py [--examples 2000] [--log /tmp/fuzz.json]

Exit status 0 if no example gave exit 1 or a hang; the counts are printed and, with --log,
written with the first failing inputs.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import tempfile
import time
import tomllib
from collections import Counter
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

import camless.io.plots
import camless.optimisation.pipeline
from camless.cli import app

ROOT = Path(__file__).resolve().parents[1]
BASE_TOML = ROOT / "tests" / "bad_inputs" / "valid.toml"
BASE_CSV = ROOT / "tests" / "bad_inputs" / "valid.csv"
BASE = tomllib.loads(BASE_TOML.read_text(encoding="utf-8"))
TIMEOUT_S = 60  # s of CPU time of one example (ITIMER_PROF): a shared machine's load does not count
WALL_LIMIT_S = 600  # s of wall time: an example blocked without using the CPU (a FIFO read)
STUB_EXIT = 99  # optimise reached its solve: every option was accepted
SHARES = {"problems": 0.5, "tables": 0.25, "options": 0.25}

UNITS = [
    "",
    "MPa",
    "bar",
    "Pa",
    "kPa",
    "GPa",
    "m",
    "mm",
    "um",
    "cm^3",
    "m^2",
    "m^3/(s*Pa)",
    "g",
    "kg",
    "ug",
    "N",
    "N/m",
    "N*m/A",
    "N*s/m",
    "N*m*s",
    "kg*m^2",
    "kg/m^3",
    "A",
    "mA",
    "A/s",
    "s",
    "ms",
    "us",
    "deg",
    "rpm",
    "rps",
    "rev/s",
    "Hz",
    "1/s",
    "m/s",
    "gauge",
    "MPa gauge",
    "barg",
    "abs",
    "psi",
    "degC",
    "(",
    "**2",
    "m^999",
    "MPaa",
    "m/s/s",
    "rad/s",
]
JUNK = st.text(alphabet=st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=40)


def magnitudes():
    return st.one_of(
        st.floats(allow_nan=True, allow_infinity=True),
        st.sampled_from([0.0, -0.0, 1e-300, 1e300, 1e308, -1.0, 1e-30, 1e30, 1e9]),
        st.floats(-1e4, 1e4),
    )


def quantity_text():
    """Strings a user might write as a quantity, well-formed or not."""
    number = st.one_of(magnitudes().map(repr), st.sampled_from(["nan", "inf", "-inf", "1e", "."]))
    return st.one_of(
        st.builds(
            lambda n, u, sep: f"{n}{sep}{u}",
            number,
            st.sampled_from(UNITS),
            st.sampled_from([" ", "", "  "]),
        ),
        JUNK,
        st.builds(lambda k: "6 " + "M" * k + "Pa", st.integers(100, 20000)),
    )


def toml_values():
    scalar = st.one_of(
        quantity_text(), magnitudes(), st.integers(-(2**63), 2**63 - 1), st.booleans()
    )
    return st.one_of(
        scalar,
        st.lists(scalar, max_size=4),
        st.fixed_dictionaries({"value": quantity_text()}),
        st.dictionaries(st.sampled_from(["value", "meaning", "vlaue"]), scalar, max_size=2),
    )


def gas_traces():
    nums = st.one_of(
        magnitudes(), st.booleans(), st.text(max_size=4), st.lists(st.floats(), max_size=2)
    )
    return st.fixed_dictionaries(
        {
            "unit": st.one_of(
                st.sampled_from(["MPa", "bar", "kPa", "MPa gauge", "m", ""]), JUNK, st.integers()
            ),
            "crank_deg": st.lists(st.one_of(st.floats(-720, 720), nums), max_size=6),
            "p_cyl": st.lists(nums, max_size=6),
        }
    )


def scaled(draw, value):
    """The base value with its number scaled (same unit): most such problems load and run."""
    if not isinstance(value, str) or not value.strip():
        return draw(magnitudes())
    number, _, unit = value.partition(" ")
    factor = draw(
        st.one_of(
            st.floats(0.2, 5.0),
            st.sampled_from([1e-12, 1e-6, 1e-3, 0.01, 0.1, 10.0, 100.0, 1e3, 1e6, 1e12, -1.0, 0.0]),
        )
    )
    try:
        return f"{float(number) * factor!r} {unit}".strip()
    except ValueError:
        return value


@st.composite
def problems(draw) -> dict:
    """The valid base with one to three values replaced, scaled or removed."""
    data = json.loads(json.dumps(BASE))
    for _ in range(draw(st.integers(1, 3))):
        table = draw(st.sampled_from(["drive", "scenario", "ocp", "gas", "top"]))
        if table == "gas":
            data["scenario"]["gas"] = draw(gas_traces())
        elif table == "top":
            data[draw(st.sampled_from(["name", "description", "extra"]))] = draw(
                st.one_of(JUNK, st.text(min_size=200, max_size=400), toml_values())
            )
        else:
            keys = sorted(
                set(data.get(table, {}))
                | {"intervals", "max_iter", "coarse_start", "homotopy_steps", "pre_intervals"}
                if table == "ocp"
                else data[table]
            )
            key = draw(st.sampled_from(keys))
            roll = draw(st.integers(0, 9))  # hypothesis leans to small draws: scaling first
            if roll <= 5 and key in data.get(table, {}) and table != "ocp":
                data[table][key] = scaled(draw, data[table][key])
            elif roll == 6 and key in data.get(table, {}):
                del data[table][key]
            else:
                value = draw(
                    st.one_of(toml_values(), st.integers(-10, 10**12), st.floats(-1e12, 1e12))
                    if table == "ocp"
                    else toml_values()
                )
                data.setdefault(table, {})[key] = value
    return data


def toml_text(data: dict) -> str:
    """TOML for the nested dict of problems() (strings, numbers, booleans, lists, tables)."""
    lines = [f"{k} = {_toml(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for name, tab in data.items():
        if isinstance(tab, dict):
            lines += ["", f"[{name}]"]
            lines += [
                f"{k} = {_toml(v)}"
                for k, v in tab.items()
                if not (isinstance(v, dict) and k == "gas")
            ]
            if isinstance(tab.get("gas"), dict):
                lines += ["", f"[{name}.gas]"]
                lines += [f"{k} = {_toml(v)}" for k, v in tab["gas"].items()]
    return "\n".join(lines) + "\n"


def _toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return "{ " + ", ".join(f"{json.dumps(k)} = {_toml(x)}" for k, x in v.items()) + " }"


@st.composite
def tables(draw) -> str:
    t_col = draw(st.sampled_from(["t_s"] * 4 + ["t_ms", "t_us", "t_min", "time", ""]))
    i_col = draw(st.sampled_from(["current_A"] * 4 + ["current_mA", "current_kA", "i"]))
    scale_t = {"t_ms": 1e3, "t_us": 1e6}.get(t_col, 1.0)
    scale_i = {"current_mA": 1e3}.get(i_col, 1.0)
    n = draw(st.integers(0, 40))
    usual = draw(st.integers(0, 3)) < 3
    times = sorted(
        draw(
            st.lists(
                st.floats(-3e-3, 20e-3, allow_nan=False),
                min_size=n,
                max_size=n,
                unique=draw(st.integers(0, 4)) > 0,
            )
        )
    )
    if usual:  # the usual span, from the holding state before lift-off to after the window
        times = [-2e-3] + times + [16e-3]
    cur = st.one_of(
        st.floats(-0.03, 0.03), st.floats(-0.03, 0.03), st.floats(-0.0301, 0.0301), magnitudes()
    )
    rows = []
    for k, t in enumerate(times):
        c = -3e-3 if usual and k == 0 else draw(cur)
        cell_t = (
            draw(st.one_of(st.just(repr(t * scale_t)), JUNK))
            if draw(st.integers(0, 19)) == 0
            else repr(t * scale_t)
        )
        rows.append(f"{cell_t},{c * scale_i!r}" + draw(st.sampled_from(["", "", "", ",5", ";"])))
    return "\n".join([f"{t_col},{i_col}"] + rows) + "\n"


OPTION_TEXT = st.one_of(
    quantity_text(), st.integers(-(10**6), 10**6).map(str), st.floats().map(repr)
)


@st.composite
def options(draw) -> list[str]:
    if draw(st.booleans()):
        argv = ["simulate", str(BASE_TOML), "--command", str(BASE_CSV)]
        for opt in ("--rpm", "--supply-pressure"):
            if draw(st.booleans()):
                argv += [opt, draw(OPTION_TEXT)]
        return argv
    argv = ["optimise", str(BASE_TOML)]
    for opt in (
        "--sample",
        "--seat-velocity",
        "--buffer-velocity",
        "--intervals",
        "--rpm",
        "--supply-pressure",
    ):
        if draw(st.integers(0, 2)) == 0:
            argv += [opt, draw(OPTION_TEXT)]
    return argv


class Hang(BaseException):
    """The alarm: a BaseException, so that no ``except Exception`` on the way swallows it."""


def _alarm(signum, frame):
    raise Hang


class Fuzz:
    """Runs examples and counts their exit codes; keeps the first failing inputs."""

    def __init__(self, work: Path, log: Path | None = None):
        self.work, self.runner, self.log = work, CliRunner(), log
        self.counts: dict[str, Counter] = {k: Counter() for k in SHARES}
        self.failures: list[dict] = []
        self.samples: dict[str, list[str]] = {}  # "phase exit": the first messages
        self.slowest = (0.0, None)
        self.n = 0

    def run(self, phase: str, argv: list[str], files: dict[str, str | bytes]) -> None:
        self.n += 1
        for name, text in files.items():
            (self.work / name).write_bytes(text if isinstance(text, bytes) else text.encode())
        argv = argv + (
            ["--out", str(self.work / "out")] if argv[0] in ("simulate", "optimise") else []
        )
        if self.log:  # the example under way: a run killed in a C call that no alarm can
            # interrupt leaves it here
            current = dict(
                phase=phase,
                argv=argv,
                files={k: v if isinstance(v, str) else repr(v) for k, v in files.items()},
            )
            self.log.with_suffix(".current.json").write_text(json.dumps(current))
        t0 = time.perf_counter()
        signal.setitimer(signal.ITIMER_PROF, TIMEOUT_S)
        signal.alarm(WALL_LIMIT_S)
        try:
            res = self.runner.invoke(app, argv, catch_exceptions=True)
            code = res.exit_code
            detail = res.output[-2000:]
            if res.exception is not None and not isinstance(res.exception, SystemExit):
                code = 1
                detail = f"{type(res.exception).__name__}: {res.exception}"[:2000]
        except Hang:
            code, detail = (
                "hang",
                (f"no answer after {TIMEOUT_S} s of CPU time or {WALL_LIMIT_S} s of wall time"),
            )
        finally:
            signal.setitimer(signal.ITIMER_PROF, 0)
            signal.alarm(0)
        wall = time.perf_counter() - t0
        if wall > self.slowest[0]:
            self.slowest = (wall, argv)
        self.counts[phase][str(code)] += 1
        seen = self.samples.setdefault(f"{phase} {code}", [])
        if len(seen) < 8:
            seen.append(detail.strip().splitlines()[0][:300] if detail.strip() else "")
        if code in (1, "hang") and len(self.failures) < 50:
            self.failures.append(
                dict(
                    phase=phase,
                    argv=argv,
                    files={
                        k: (v[:4000] if isinstance(v, str) else repr(v[:4000]))
                        for k, v in files.items()
                    },
                    exit=code,
                    detail=detail,
                    wall_s=round(wall, 1),
                )
            )
            if self.log:  # as they happen: a run stopped early still shows them
                self.log.with_suffix(".failures.jsonl").open("a").write(
                    json.dumps(self.failures[-1]) + "\n"
                )
        if self.n % 100 == 0:
            print(
                f"{self.n} examples: "
                + ", ".join(f"{k} {dict(v)}" for k, v in self.counts.items()),
                flush=True,
            )


def _stub_solve(*args, **kwargs):
    raise SystemExit(STUB_EXIT)


def _stub_plot(path, *args, **kwargs):
    """A placeholder figure: drawing lift.png (about a second) is not what is fuzzed."""
    Path(path).write_bytes(b"")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--examples", type=int, default=2000, help="examples in all (default 2000)")
    ap.add_argument("--log", type=Path, help="JSON file for the counts and the failing inputs")
    args = ap.parse_args()
    signal.signal(signal.SIGALRM, _alarm)
    signal.signal(signal.SIGPROF, _alarm)
    camless.optimisation.pipeline.optimise = _stub_solve  # no NLP: the options are the subject
    camless.io.plots.plot_run = _stub_plot
    wall = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="camless-fuzz-") as tmp:
        fz = Fuzz(Path(tmp), args.log)
        csv_text = BASE_CSV.read_text(encoding="utf-8")

        def phase(name, strategy, body):
            n = max(1, round(SHARES[name] * args.examples))
            cfg = settings(
                max_examples=n,
                deadline=None,
                database=None,
                derandomize=False,
                suppress_health_check=list(HealthCheck),
            )
            cfg(given(strategy)(body))()

        def problem_case(case):
            data, which = case
            p = fz.work / "p.toml"
            argv = (
                ["simulate", str(p), "--command", str(fz.work / "c.csv")]
                if which < 4
                else ["simulate", str(p)]
                if which == 4
                else ["calibrate", str(p)]
                if which == 5
                else ["optimise", str(p)]
            )
            fz.run("problems", argv, {"p.toml": toml_text(data), "c.csv": csv_text})

        def table_case(text):
            fz.run(
                "tables",
                ["simulate", str(BASE_TOML), "--command", str(fz.work / "c.csv")],
                {"c.csv": text},
            )

        def option_case(argv):
            fz.run("options", argv, {})

        phase("problems", st.tuples(problems(), st.integers(0, 19)), problem_case)
        phase("tables", tables(), table_case)
        phase("options", options(), option_case)
    total = Counter()
    for c in fz.counts.values():
        total.update(c)
    summary = dict(
        examples=fz.n,
        wall_s=round(time.perf_counter() - wall, 1),
        counts={k: dict(v) for k, v in fz.counts.items()},
        total=dict(total),
        exit_1=total.get("1", 0),
        hangs=total.get("hang", 0),
        slowest_s=round(fz.slowest[0], 2),
        slowest_argv=fz.slowest[1],
        samples=fz.samples,
        failures=fz.failures,
    )
    print(
        json.dumps({k: v for k, v in summary.items() if k not in ("failures", "samples")}, indent=1)
    )
    if args.log:
        args.log.write_text(json.dumps(summary, indent=1, default=str) + "\n")
    return 0 if summary["exit_1"] == 0 and summary["hangs"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
