"""Stateless actor processes: ViZDoom with the thesis's preprocessing, streaming experience."""
