"""Setpoints, feedforward and feedback for flexible motion systems, as engine blocks."""
