"""Modelling toolkit of chapter 2 of Ranka (2016): modal models and reduction, axis coupling
(RGA), interval models, FRF estimation and OKID/ERA identification.

Submodules are imported lazily by their users; import e.g. ``qftsynth.modeling.okid``.
"""
