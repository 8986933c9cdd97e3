"""groanmeter: brake creep-groan analysis and stick-slip simulation.

After Crowther & Singh, Noise Control Eng. J. 56(4) 235-255 (2008).
"""

__version__ = "0.1.0"
