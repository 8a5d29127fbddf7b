"""The orchestrator: the only package that knows Ray and Redis.

Importing it sets Ray's loopback-only variables (see orchestrator/cluster.py) before anything can import
Ray: Ray reads some of them once, when its constants module is first imported.
"""

from orchestrator.cluster import set_safe_env

set_safe_env()
