"""The autopilot seam and its three variants: ideal, fixed-servo and emulated avionics."""
