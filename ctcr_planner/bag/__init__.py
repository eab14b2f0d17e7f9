"""rosbag2-compatible MCAP recording and replay, and plots from a bag.

``BagRecorder`` (recorder.py) records topics of a node into ``<bag>/<bag>_0.mcap`` +
``metadata.yaml``; ``Bag`` (reader.py) reads a bag, ``BagReplayer`` (replay.py) republishes it;
plots.py draws the paper's figures; cli.py registers the ``plot`` and ``bag-info`` verbs (``replay``: ctcr_planner.nodes.cli).
"""
