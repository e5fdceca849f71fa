"""Facts about the config fields that both the config and the seeded generator need.

``IDENTITY_OPTIONAL``: fields added after the first sweeps were run, with the default under
which they are left out of a task's identity (``sweep.spec.task_identity``) and of the seeded
generator's key (``randomness.parameter_key``), so adding a field changes neither.
"""
IDENTITY_OPTIONAL = {"order": 2, "trajectory": "every", "perturbation": 0.0, "seed": 0,
                     "kT": 0.0, "no_field": False, "solver": "auto",
                     "summation": "auto", "filaments": None, "radius": None,
                     "initial": None, "repulsion": "explicit"}
