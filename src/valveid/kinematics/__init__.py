"""Cam shape (Eq. 7), follower geometry, contact search and the kinematics table."""
