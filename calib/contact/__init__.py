"""A single contact pressed, unloaded and pulled off in LIGGGHTS, against calib's closed form.

``model`` holds the closed forms (EEPA, Hertz + sJKR2) as LIGGGHTS 3.8.0 computes them, ``deck``
plans and renders the two-body deck, ``run`` runs it and compares, ``cli`` is ``calib contact``.
"""

from .model import Contact, contact_of, eepa_force, hertz_sjkr2_force, normal_force

__all__ = ["Contact", "contact_of", "eepa_force", "hertz_sjkr2_force", "normal_force"]
