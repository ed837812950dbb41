"""wcore: the science of wsweep (the Ant World, W-learning, GA operators).

Knows nothing of networks or disks.  See SPEC sections 1-4 and the paper.
"""

__version__ = "0.1.0"
