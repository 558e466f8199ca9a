"""Built-in detector plugins (none registered yet: Tri-Info and the baselines land with the detection pipeline)."""
