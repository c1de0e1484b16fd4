"""Independent verification (``gcs verify``): the exact mean-square test of the linear
closed loop as implemented, and the seeded Monte Carlo of the nonlinear faulted plant on a
virtual clock. Nothing here imports :mod:`gcs.design`: the check does not trust the
synthesis."""
