"""Stage 1, pure physics.

Valve mass flow, chamber pressure and temperature, piston force, PWM.
"""
