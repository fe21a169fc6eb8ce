"""Benchmarks run by `make bench` (`python -m bench`): each bench/bench_*.py module's ``main()`` prints a table."""
