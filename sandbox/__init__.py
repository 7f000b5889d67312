"""Runs untrusted controllers: runner backends, the 2021 wire protocol, the episode harness, the runner image."""
