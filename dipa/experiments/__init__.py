"""Experiments that train and measure: the toy fork (paper Fig. 3)."""
