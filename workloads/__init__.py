"""Units of work as plain functions with typed configs and results; nothing here knows of Ray."""
