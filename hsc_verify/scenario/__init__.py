"""Scenarios (game.md): the obstacle scenario's parameters, paths and collision geometry."""
