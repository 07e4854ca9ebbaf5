"""Typed parameter schemas shared by nodes, runner and tests."""
