"""The thesis application built on the tapdem library: the reproduction of Ching (2014) chapter by
chapter (:mod:`tapdem.studies.reproduce`), the census of its claims (:mod:`tapdem.studies.census`),
the speed-accuracy studies (:mod:`tapdem.studies.study`, :mod:`tapdem.studies.study_thesis`), the
benchmarks (:mod:`tapdem.studies.bench`) and the measurements behind the thesis-bed verdicts
(:mod:`tapdem.studies.probe`).

These modules use only the library's public API (the names ``tapdem`` and its modules export
without a leading underscore); the library never imports them. ``tests/test_layers.py`` keeps both
rules. The command line (``tapdem reproduce``, ``tapdem study``, ``tapdem bench``, ``tapdem probe``) reaches them
through :mod:`tapdem.cli`.
"""
