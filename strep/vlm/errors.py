"""Errors of the VLM layer; all are bad input to a stage (exit 2, SPEC section 8)."""

from __future__ import annotations

from strep.errors import StrepInputError


class VLMError(StrepInputError):
    """The VLM could not give a usable reply."""


class VLMUnavailable(VLMError):
    """The server could not be reached or kept failing after the bounded retries."""


class ReplyMissing(VLMError):
    """A stage needs a recorded reply that the scene's ``vlm/`` folder does not hold."""


class ReplyInvalid(VLMError):
    """A reply failed validation (after the bounded retries, or at once when recorded).

    ``errors`` lists every problem of the last reply, each naming its field.
    """

    def __init__(self, message: str, errors: list[str]) -> None:
        super().__init__(message)
        self.errors = list(errors)
