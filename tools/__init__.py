"""tools: the ``gsq`` command line, design and report tools, benchmarks."""
