"""Tools for people: ``flight-sim render`` (one camera view) and ``flight-sim map`` (the top-down map)."""
