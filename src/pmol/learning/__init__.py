"""pmol.learning."""
