"""Experiments that reproduce the paper's figures and sweep its settings (DESIGN §8)."""
