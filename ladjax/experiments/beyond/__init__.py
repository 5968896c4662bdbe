"""Experiments beyond the paper: latent takeovers, blended control, cross-course
generalisation and the expert count (``ladjax experiment ...``)."""
