"""Kalman filter on the simplified bench model; kalman_node estimates the unmeasured states."""
