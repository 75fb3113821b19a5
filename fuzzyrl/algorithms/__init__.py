"""The papers' learners: tensors in, tensors out; they never import the simulators.

* :mod:`.online_fcs` -- P1: the on-line GA fuzzy classifier system and P1's HFLC;
* :mod:`.tbf_ensemble` -- P4: the ensemble of Fuzzy ART learners with time-before-failure Q.

A trainer (``fuzzyrl.trainers``) wires one of these to a simulator (``fuzzyrl.envs``).
"""
