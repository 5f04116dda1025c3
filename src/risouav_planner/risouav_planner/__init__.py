"""RISoUAV planner: scenarios, LoS world, channel, energy, Stage 1 and Stage 2 (paper Sec. III)."""
