"""Reports: files, tables and figures of runs."""
