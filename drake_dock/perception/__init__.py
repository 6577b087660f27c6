"""Perception: point-cloud preprocessing, GO-ICP global registration, GICP tracking, blob features."""
