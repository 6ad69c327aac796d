"""Traffic: intake of reports, Kalman tracks, and the traffic picture handed to planning."""
