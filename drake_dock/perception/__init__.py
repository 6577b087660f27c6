"""Perception: point-cloud preprocessing, GO-ICP registration, GICP tracking, blob features."""
