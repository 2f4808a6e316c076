"""Walks along a run: the stance rule and the zero moment point against the support polygon
(the walking view of any joint trajectory), and commanded walks through a gait family."""
