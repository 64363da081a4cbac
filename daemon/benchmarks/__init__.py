"""Benchmark implementations for `lidarloc bench`; one module per benchmark, registered in
`daemon/bench.py`."""
