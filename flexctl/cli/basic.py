"""Placeholder: config and kinematics commands are added here."""
