"""OpenIGTLink in and out: a PLUS-like stream to the tracker topics, the graph's state to Slicer."""
