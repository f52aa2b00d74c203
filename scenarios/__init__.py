"""Scenarios: the typed, strict schema, the scenario record, reference trajectories and the shipped files."""
