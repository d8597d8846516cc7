"""pmol.scenario."""
