"""Plots and paper-style tables from evaluation, simulation and experiment outputs."""
