"""Stage 3, the closed loop in time.

Simulator, sensors, health checks, contacts, the compiled loop, recordings and run folders.
"""
