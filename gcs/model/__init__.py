"""The models: plant, faults and nonlinearities, true gimbal physics, delay-mode Markov
chains, link models, the actuator's choice by age, the age chain, and scenario files.

Pure and sans-IO; every other layer builds on these. A real gimbal replaces
:mod:`gcs.model.physics` and :mod:`gcs.model.actuator`, never the rest.
"""
