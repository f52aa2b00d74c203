"""Control laws: FNHNTSMC + EFESO and the seed's baselines (pure maths, no I/O)."""
