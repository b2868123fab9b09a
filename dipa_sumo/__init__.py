"""The `dipa-sumo` command: wires dipa, sumo_scenarios, cosim and analysis together."""
