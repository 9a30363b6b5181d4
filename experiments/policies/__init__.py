"""Restoring a committed run's trained policy by retraining it bit for bit (restore.py)."""
