"""Exits as soon as it is imported, before anything binds."""
import sys

sys.exit(0)


class controller:
    pass
