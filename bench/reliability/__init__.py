"""Reliability benches (`python -m bench.reliability fuzz|overload|soak`) against a live service process."""
