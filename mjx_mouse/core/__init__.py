"""Layer 1, the simulation core: pure, jittable JAX stages (muscles, CPG, cerebellum, protocol,
event recorder), the MJCF model, the parameter pytree, and the closed loop that joins them.
Imports nothing above it (no config files, no analysis, no commands)."""
