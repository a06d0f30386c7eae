"""Layer 3, analysis: gait events and metrics from recorder buffers and traces, differentiable
objectives, statistics over seeds, figures. Imports the core and the config layer, never the
commands."""
