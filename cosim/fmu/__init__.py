"""FMUs: loading and stepping them, isolation, built-in models, inspection, linearization of third-party FMUs."""
