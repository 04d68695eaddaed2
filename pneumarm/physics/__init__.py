"""Stage 1, pure physics: valve mass flow, chamber pressure and temperature, piston force, PWM."""
