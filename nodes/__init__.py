"""The Zenoh nodes (plant, controller, recorder), their transport and the bus <-> side conversions."""
