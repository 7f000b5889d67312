"""Evaluating submissions, the same way in every queue mode: cheap upload checks for the API, and
the evaluate step a worker runs (CHEM: parse + simulate; ROBO: the sandbox runs the controller)."""
