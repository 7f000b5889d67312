"""Helpers shared by tests in several folders (not part of any production package)."""
