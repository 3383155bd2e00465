"""Result folders, tables (CSV, JSON), figures and ECU maps (CSV, DCM)."""
