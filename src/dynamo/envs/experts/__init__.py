"""Scripted experts: oracles that read the simulator's state to make demonstrations."""
