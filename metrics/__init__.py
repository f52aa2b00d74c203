"""Run records and the seed paper's metrics (ISE, RMSE, IADU, settling): pure numpy, no I/O."""
