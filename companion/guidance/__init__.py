"""Guidance: routes planned and checked against the traffic picture, and the replanning loop."""
