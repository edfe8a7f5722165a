"""Interchangeable solvers for blabench, one module per method.

Two families: ``paths`` (path cost matrices) and ``assignment``.
"""
