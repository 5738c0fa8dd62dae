"""Policies as controllers: the observation a learning agent sees, saved linear policies, and
the ``policy`` controller that runs either (a file, or a callable by import path)."""
