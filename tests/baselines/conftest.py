"""Baseline-test helpers; the session-wide Ray fixture is in tests/conftest.py."""
