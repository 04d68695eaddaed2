"""What the arm is asked to do: scripted motions, their trajectories and the capability check."""
