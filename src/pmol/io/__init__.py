"""Input and output: flight records, PX4 logs, atomic writes."""
