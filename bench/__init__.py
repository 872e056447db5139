"""Performance benchmarks of the grasp service: `python -m bench {stages,ladder,flops,locust,ort-tuning,all}`.

Each benchmark is bounded, talks to the service over loopback only, prints a table and writes JSON (and plots)
under bench/results/. Machines are shared and noisy, so every goal is a ratio of figures measured in one run and
every result records the CPU pressure around it.
"""
