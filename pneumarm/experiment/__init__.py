"""One experiment end to end: a motion run, a step protocol, the paper's reproduction."""
