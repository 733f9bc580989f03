"""xsf-sitl: a MAVLink SITL of the flexible XSF quadrotor."""
