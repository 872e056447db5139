"""sim_harness"""
