"""Benchmarks behind `curiofly bench ...`: each module has `main(argv) -> int` and prints JSON on request."""
