"""What the study refuses, as its own exceptions: each names the HTTP status the server answers it with (the
message is the answer's detail). Only server.py turns them into HTTP responses."""

from __future__ import annotations

from typing import Optional


class StudyError(Exception):
    """A request the study refuses. A subclass names its HTTP `status` and, where the message never varies, its
    `message`, as class keywords: `class Gone(StudyError, status=410, message="gone")`."""

    status: int = 400
    message: str = ""

    def __init_subclass__(cls, status: Optional[int] = None, message: Optional[str] = None, **kwargs):
        super().__init_subclass__(**kwargs)
        if status is not None:
            cls.status = status
        if message is not None:
            cls.message = message

    def __init__(self, message: Optional[str] = None):
        super().__init__(message or self.message)


class UnknownSession(StudyError, status=404, message="unknown session"):
    """No participant has this token."""


class WrongCsrf(StudyError, status=403, message="missing or wrong CSRF token"):
    """A form posted without its session's CSRF token."""


class StaleSubmission(StudyError, status=409, message="this page was already submitted; reload to continue"):
    """A form posted for a page the participant has already left."""


class EnrollmentClosed(StudyError, status=403, message="this study takes participants by invitation only"):
    """`/join` while [study] open_enrollment is off."""


class BadExternalId(StudyError, status=422, message="pid: 1-128 letters, digits, '_', '-', '.'"):
    """An external participant id (`pid`) that is not 1-128 letters, digits, '_', '-', '.'."""


class NotAForm(StudyError, status=409):
    """A form posted while the participant's current page is a game or the end."""


class InvalidAnswers(StudyError, status=422):
    """Answers that do not fit the page's questions (protocol.AnswerError's message)."""


class GameRefused(StudyError, status=409):
    """No game for this participant now (the page is not a game, or no partner came); told over the websocket."""
