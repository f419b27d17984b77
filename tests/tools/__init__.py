"""Test and benchmark tooling: a scripted operator, server launcher, video probe, dashboard tab.

Not part of the installed package (docs/client.md, docs/video.md).
"""
