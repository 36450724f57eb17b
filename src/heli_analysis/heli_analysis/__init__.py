"""heli_analysis: offline metrics (Section V, Tables 5-7) and reports computed from recorded bags."""
