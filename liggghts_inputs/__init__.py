"""Package data (templates, inputs, configs); no code."""
