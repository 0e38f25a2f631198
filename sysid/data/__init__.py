"""Data: flight logs -> canonical datasets (readers, quality checks, grid, segments, frames)."""
