"""Targets, camera and observation, rewards and the tracking environment."""
