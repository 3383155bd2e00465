"""Many operating points: speed sweeps with warm starts, the required supply pressure."""
