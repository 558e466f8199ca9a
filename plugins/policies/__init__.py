"""Built-in policy plugins (none registered yet: LeRobot ACT, Diffusion Policy and scripted experts land later)."""
