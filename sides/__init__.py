"""The two sides of a run (plant side, controller side), the simulated sides and the lockstep runner."""
