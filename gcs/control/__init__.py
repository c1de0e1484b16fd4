"""Controllers that run at the ground station: the remote controller (estimator and a gain
per age mode), the conventional controller it is compared with, and the gain schedule file
that ``gcs design`` writes."""
