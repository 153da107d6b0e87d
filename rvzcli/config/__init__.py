"""Experiment files: schema, parsing, writing back; the scenario files."""
