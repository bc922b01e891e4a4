"""curiofly: curiosity-driven RL for low-level quadcopter flight control.

Importing the package registers the Gymnasium ids ``curiofly/L2FC-v0`` and ``curiofly/Hover-v0``
(`curiofly.registration`), without importing gymnasium or torch itself.
"""

from curiofly.registration import register_on_gymnasium_import

__version__ = "0.1.0"

register_on_gymnasium_import()
