"""One experiment end to end.

A motion run, a step protocol, the paper's reproduction.
"""
