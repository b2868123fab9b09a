"""Errors a user can fix (unknown scenario, SUMO missing or failing); the CLI prints one line."""


class ScenarioError(Exception):
    """What was wrong with a scenario request or a SUMO run, and how to fix it."""
