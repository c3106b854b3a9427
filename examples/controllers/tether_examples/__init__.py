"""Example controllers for Tether (docs/controllers.md), registered by entry point:

- ``ji-egerstedt``: :class:`tether_examples.ji_egerstedt.JiEgerstedt`
- ``leader-follower``: :class:`tether_examples.leader_follower.LeaderFollower`
"""
