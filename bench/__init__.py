"""The bench: scenarios, runner, metrics, reports and the `bench` CLI."""
