"""Baselines the paper compares with: independent GPs, Lau et al. 2009, Perlin noise."""
