"""Evaluation: rollouts and tracking metrics, PD tuning, agent selection, test scenarios."""
