"""Stage 4, controllers: the protocol they implement, the registry that finds them, gain design
and step-response metrics."""
