"""Per-student parameter variants: deterministic perturbations from the student id and an instructor secret.

``seed = HMAC-SHA256(secret, assignment name + student id)`` seeds a ``numpy.random.Generator``; each
listed parameter is multiplied by ``1 + s * U(-1, 1)`` with its spread ``s``. Without the secret the
numbers cannot be recomputed, so neighbours cannot derive each other's parameters; with it the grader
recomputes exactly the handout's numbers (nothing needs to be stored).
"""

from __future__ import annotations

import hashlib
import hmac
import os
import re
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from labsuite.errors import InputError

__all__ = ["student_rng", "student_parameters", "read_secret", "validate_student_id"]

_ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.@+-]{0,63}$")


def validate_student_id(student_id: str) -> str:
    """Return ``student_id`` if it is a safe identifier (letters, digits, ``_.@+-``, at most 64 characters)."""
    if not isinstance(student_id, str) or not _ID_RE.match(student_id):
        raise InputError(f"student id {student_id!r}: expected 1-64 characters of letters, digits and _.@+- "
                         "(starting with a letter or digit)")
    return student_id


def student_rng(assignment: str, student_id: str, secret: bytes) -> np.random.Generator:
    """The student's generator: PCG64 seeded by HMAC-SHA256(secret, ``assignment/student_id``).

    Parameters
    ----------
    assignment : str
        Assignment name (different assignments give unrelated variants).
    student_id : str
        The student's identifier.
    secret : bytes
        Instructor secret (at least 16 bytes).
    """
    if len(secret) < 16:
        raise InputError(f"instructor secret: {len(secret)} bytes, expected at least 16")
    digest = hmac.new(secret, f"{assignment}/{validate_student_id(student_id)}".encode(), hashlib.sha256).digest()
    return np.random.Generator(np.random.PCG64(int.from_bytes(digest, "big")))


def student_parameters(spec, student_id: str, secret: bytes) -> dict[str, float]:
    """The student's parameter values (SI units): nominal values perturbed by the spec's spreads.

    Parameters
    ----------
    spec : AssignmentSpec
        The assignment (plant, variant and ``spread``).
    student_id : str
        The student's identifier.
    secret : bytes
        Instructor secret.

    Returns
    -------
    dict
        Every parameter of the plant (name -> value); unlisted parameters keep their nominal value.
    """
    model = spec.plant_model()
    rng = student_rng(spec.name, student_id, secret)
    values = dict(model.parameter_values)
    for name in sorted(spec.spread):  # sorted: independent of the file's key order
        values[name] = float(values[name] * (1.0 + spec.spread[name] * rng.uniform(-1.0, 1.0)))
    return values


def read_secret(*, env: Mapping[str, str] | None = None, variable: str = "LABSUITE_GRADING_SECRET",
                secret_file: str | os.PathLike | None = None) -> bytes:
    """The instructor secret from ``secret_file`` or the environment variable ``variable``.

    Raises
    ------
    InputError
        If neither is set, or the secret is shorter than 16 bytes.
    """
    env = os.environ if env is None else env
    if secret_file is not None:
        try:
            secret = Path(secret_file).read_bytes().strip()
        except OSError as exc:
            raise InputError(f"secret file '{secret_file}': {exc.strerror}") from None
    elif env.get(variable):
        secret = env[variable].encode()
    else:
        raise InputError(f"instructor secret: set the environment variable {variable} or pass --secret-file")
    if len(secret) < 16:
        raise InputError(f"instructor secret: {len(secret)} bytes, expected at least 16")
    return secret
