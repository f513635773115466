"""The cross-layer algorithm: the network model, the centralized solvers, the double-price iteration, Table I, the online federate."""
