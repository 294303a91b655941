"""Tests of eed.gait: walking trajectory, phases, controller, losses, control space."""
