"""Stage 3, the closed loop in time: simulator, sensors, health checks, contacts, the compiled
loop, recordings and run folders."""
