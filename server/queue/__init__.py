"""The evaluation queue. The database is the source of truth: workers claim rows with leases,
heartbeats renew them, results are recorded once, a janitor repairs whatever a crash left behind.
Dispatch (embedded executor or, later, Celery) only says "look at the queue"."""
