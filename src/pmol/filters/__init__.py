"""pmol.filters."""
