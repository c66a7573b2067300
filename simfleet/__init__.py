"""What stands in for the world: scenarios, simulators (one fleet, many fleets), simulated robots and network."""
