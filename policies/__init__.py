"""Navigation policies: the numpy firmware form and its evaluation (torch-free), and training (torch).

Importing this package never imports torch: ``training``, ``export`` and ``kl_finetune`` do, and
only those need the ``train`` extra.
"""

from .numpy_policy import DEFAULT_POLICY, NumpyPolicy, PolicyFileError, load_policy

__all__ = ["DEFAULT_POLICY", "NumpyPolicy", "PolicyFileError", "load_policy"]
