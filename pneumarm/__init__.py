"""pneumarm: pneumatic robot arms in MuJoCo."""
