"""Verification studies: each measures an error against a reference (an analytic law, an independent
integration of the same laws, or the most accurate setting), and what it costs. `fluidsweep verify
WHAT`; `fluidsweep bench` keeps the throughput benchmarks."""
