"""camless: coil-current design for an electrohydraulic camless valve drive by optimal control."""
