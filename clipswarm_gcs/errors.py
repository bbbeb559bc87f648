"""The one exception type for mistakes a user can fix.

Every stage raises `UserError` for bad input (a missing file, an impossible
limit, an unknown model); `cli.py` turns it into one line on stderr and exit
code 2. Anything else is a bug and keeps its traceback.
"""


class UserError(Exception):
    """Bad input: the message says what is wrong and what to do about it."""
