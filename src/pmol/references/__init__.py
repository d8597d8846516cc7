"""pmol.references."""
