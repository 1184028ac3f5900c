"""Navigation policies: the numpy firmware form and its evaluation (torch-free), and training (torch).

Importing this package never imports torch: ``training``, ``export``, ``kl_finetune`` and
``multi_agent`` do, and only those need the ``train`` extra (``multi_evaluation`` does not).
"""

from .numpy_policy import DEFAULT_POLICY, NumpyPolicy, PolicyFileError, load_policy

__all__ = ["DEFAULT_POLICY", "NumpyPolicy", "PolicyFileError", "load_policy"]
