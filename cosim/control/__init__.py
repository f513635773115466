"""The control maths: LTI models, IPESH, wave variables, passivity, the utility function (python-control)."""
