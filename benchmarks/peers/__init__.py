"""Peer implementations of jaxcell problems built on other finite-element libraries, for
side-by-side checks of the results and timings (``benchmarks/bench_peer.py``)."""
