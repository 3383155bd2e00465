"""The price of robustness (camless.campaigns.robust_price, ``camless robust-price``).

The command line runs at 3000 rpm / 6 MPa on the shared nominal optimum with two fractions: the
zero spread (the robust optimum is the nominal one) and the declared spread with an Ipopt cap
that the multi-scenario solve cannot converge in at the full spread (a failed design is a row with its message and
the command exits 4). The open-loop limit's bisection is checked on a known rate function.
"""

from __future__ import annotations

import csv
import json
from types import SimpleNamespace

import pytest
from typer.testing import CliRunner

from camless.campaigns.robust_price import LIMIT_TOL, check_fractions, open_loop_limit
from camless.cli import app, price_rows
from camless.errors import InputError

runner = CliRunner()
EDGE = 0.03  # the synthetic table lands softly up to this fraction of the spread


def _rows(*pairs):
    return [dict(spread_fraction=f, nominal_rate=r, passes=False) for f, r in pairs]


def test_open_loop_limit_brackets_the_edge_of_the_rate():
    calls = []

    def rate_at(f):
        calls.append(f)
        return 1.0 if f <= EDGE else 0.0

    lim = open_loop_limit(rate_at, _rows((0.0, 1.0), (0.25, 0.0), (1.0, 0.0)), 0.95)
    assert lim["nominal_fraction"] <= EDGE < lim["nominal_fails_at"]
    assert lim["nominal_fails_at"] - lim["nominal_fraction"] <= LIMIT_TOL
    assert all(0.0 < f < 0.25 for f in calls)  # only inside the grid's bracket
    assert lim["robust_fraction"] is None


def test_open_loop_limit_without_a_failing_fraction_needs_no_bisection():
    lim = open_loop_limit(lambda f: pytest.fail("no bisection expected"), _rows((0.0, 1.0)), 0.95)
    assert lim["nominal_fraction"] == 0.0 and lim["nominal_fails_at"] is None


@pytest.mark.parametrize("bad", [[-0.1, 0.5], [], [11.0]])
def test_fractions_out_of_range_are_refused(bad):
    with pytest.raises(InputError, match="spread fractions"):
        check_fractions(bad)


def test_bad_fractions_exit_2_and_write_nothing(problem_file, tmp_path):
    out = tmp_path / "price"
    res = runner.invoke(
        app, ["robust-price", str(problem_file), "--fractions", "0,x", "--out", str(out)]
    )
    assert res.exit_code == 2
    assert "--fractions" in res.output
    assert not out.exists()


def test_robust_price_records_every_fraction(problem_file, tmp_path, sharing_optimum_3000):
    out = tmp_path / "price"
    args = ["robust-price", str(problem_file), "--rpm", "3000", "--supply-pressure", "6MPa"]
    args += ["--fractions", "0,1", "--scenarios", "2", "--samples", "6", "--seed", "3"]
    args += ["--input-samples", "2", "--max-iterations", "20", "--out", str(out)]
    with sharing_optimum_3000():
        res = runner.invoke(app, args)
    assert res.exit_code == 4, res.output  # the full spread's design cannot converge in 20
    assert {p.name for p in out.iterdir()} >= {"price.csv", "price.json", "price.png"}
    with open(out / "price.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [float(r["spread_fraction"]) for r in rows] == [0.0, 1.0]
    zero, full = rows
    assert zero["status"] == "passes" and float(zero["robust_rate"]) == 1.0
    assert abs(float(zero["ta_loss"])) < 1e-3
    assert full["status"] == "solver failure" and full["ta_ratio"] == ""
    assert "did not converge" in full["message"]
    rep = json.loads((out / "price.json").read_text())
    lim = rep["open_loop_limit"]
    assert rep["samples"] == 6 and rep["seed"] == 3 and rep["scenarios"] == 2
    # the bracket: the nominal table reaches the target at its lower end, not at its upper end
    trials = {t["spread_fraction"]: t["nominal_rate"] for t in lim["bisection"]}
    trials.update({float(r["spread_fraction"]): float(r["nominal_rate"]) for r in rows})
    assert trials[lim["nominal_fraction"]] >= 0.95 > trials[lim["nominal_fails_at"]]
    rates = [e["rate"]["rate"] for e in rep["inputs_alone"]]
    assert len(rates) == len(rep["inputs_alone"]) > 1 and rates == sorted(rates)
    assert "open-loop limit" in res.output


@pytest.mark.parametrize(
    ("limit", "text"),
    [
        (
            dict(nominal_fraction=0.0025, nominal_fails_at=0.005, robust_fraction=None),
            "(fails at 0.005); no robust table passes",
        ),
        (
            dict(nominal_fraction=1.0, nominal_fails_at=None, robust_fraction=0.01),
            "(no fraction fails); robust tables pass up to 0.01",
        ),
    ],
)
def test_the_printed_limit_says_what_passes(limit, text):
    nominal = SimpleNamespace(figures=dict(ta_ratio=1.2), valid=True)
    price = SimpleNamespace(
        nominal=nominal,
        samples=200,
        seed=1,
        scenarios=8,
        rows=[],
        limit=limit,
        target_rate=0.95,
        inputs=[],
    )
    row = dict((r[0], r) for r in price_rows(price))["open-loop limit"]
    assert row[2].endswith(text) and "None" not in row[2]


def test_a_loss_that_rounds_to_zero_prints_without_a_sign():
    """The zero-spread design's time-area can lie a few 1e-8 above the nominal optimum's."""
    row = dict(spread_fraction=0.0, ta_ratio=0.69, robust_rate=1.0, ta_loss=-5e-8, nominal_rate=1.0)
    price = SimpleNamespace(
        nominal=SimpleNamespace(figures=dict(ta_ratio=0.69), valid=True),
        samples=200,
        seed=1,
        scenarios=8,
        rows=[row],
        limit=dict(nominal_fraction=0.0, nominal_fails_at=None, robust_fraction=0.0),
        target_rate=0.95,
        inputs=[],
    )
    text = dict((r[0], r[2]) for r in price_rows(price))["spread x 0"]
    assert "loss 0.0%" in text and "-0.0" not in text
