"""pmol.models."""
