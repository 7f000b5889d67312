"""The ``lbd`` command line: scoring tools, the server, workers and the API client for people."""
