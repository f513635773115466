"""Each loop's models from the experiment: its utility function and its continuous closed loop."""
