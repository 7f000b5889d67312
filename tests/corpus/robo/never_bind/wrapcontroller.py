"""Starts, never binds its socket."""
import time

print("NOT-BINDING", flush=True)
time.sleep(3600)
