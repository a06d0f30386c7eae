"""Lead of the F pulse onset against each liftoff, from mjx-mouse run traces (python -m studies.flexion_lead)."""
