"""The benchmarks (``make bench``; ``python -m bench.run_all [NAME ...]``)."""
