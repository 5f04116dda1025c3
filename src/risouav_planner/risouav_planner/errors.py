"""The project's one error type for problems a user can cause (bad route, map, scenario)."""


class RisouavError(ValueError):
    """A user-caused problem, with a message that says what was wrong and where."""

    def __init__(self, message, where=None):
        self.where = where
        super().__init__(f'{where}: {message}' if where else message)
