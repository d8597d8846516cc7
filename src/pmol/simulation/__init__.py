"""pmol.simulation."""
