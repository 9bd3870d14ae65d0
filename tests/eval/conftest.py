"""The model fixtures of the model tests, shared with the evaluation tests."""

from tests.model.conftest import chair_only, fitted_chair, tiny_data  # noqa: F401
