"""Tracking while moving: odometry, an EKF, its posterior Cramer-Rao bound."""
