"""What the simulator and the autopilot both speak: the HIL contract (``hil``), MAVLink names (``mavlink``),
geodesy, rotations in numpy, mission files and the ground-station client.  Nothing here imports the dynamics."""
