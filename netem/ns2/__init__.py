"""NS2 2.35 as the reference for the ``dcf`` model: script generator, runner, trace reader, comparison.

``script`` writes the NS2 Tcl equivalent of a channel configuration, ``runner`` runs ``ns`` on it and
times it, ``trace`` reads the new-format trace into per-packet fates, ``drive`` runs ``dcf`` on the
same traffic through the model interface, ``compare`` holds the cases and the agreement rule, and
``python -m netem.ns2`` ties them together (``make validate-ns2``). Only ``runner`` needs ``ns``.
"""
