"""The drive model (CasADi expressions), crank/time conversion and cam reference, servovalve calibration."""
