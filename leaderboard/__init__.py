"""Ranking rules and the public pages, as pure functions of result rows."""
