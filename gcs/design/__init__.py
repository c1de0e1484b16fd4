"""Offline design (``gcs design``): the Markov jump model over the applied command's age and
the LMIs that synthesise and certify a mode-dependent gain schedule."""
