"""The co-simulation's federates: the RTI, the loop endpoints, the network federates, sampling clocks, exogenous signals."""
