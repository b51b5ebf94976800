"""The chaos process (``python -m faults``): breaks a live run on purpose, by plan."""
