"""What the arm is asked to do.

Scripted motions, their trajectories and the capability check.
"""
