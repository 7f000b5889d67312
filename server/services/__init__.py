"""What the service does, independent of HTTP: accounts, uploads, quotas, results, reruns.

Functions here take a SQLAlchemy session and never commit: the caller (one place per request, or
the worker's recording step) owns the transaction.
"""
