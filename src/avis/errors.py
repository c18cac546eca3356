"""Every exception avis raises on purpose (see :mod:`avis.physics.errors`).

``except avis.errors.InputError`` catches bad input (the message names the file,
field or variable); ``except avis.errors.RunError`` a run that did not complete
(``result`` keeps what was computed); ``except avis.errors.AvisError`` both.
"""

from .physics.errors import *  # noqa: F401,F403
from .physics.errors import __all__  # noqa: F401
