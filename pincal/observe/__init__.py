"""Inputs -> one observations record (corners from images, measured poses or points, with the
joint readings), for every kind of capture; observations.json in and out."""
