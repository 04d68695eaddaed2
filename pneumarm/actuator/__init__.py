"""Stage 2, the physics inside MuJoCo: actuator parameters, the one definition of the activation
layout and parameter slots, and the compiled actuator callbacks."""
