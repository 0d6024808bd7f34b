"""Store URLs as they may be shown: the password masked.

Everything that prints, logs or records a store URL (status titles, error lines, table and
figure provenance, figure metadata) shows :func:`display_url` of it; only the store itself
connects with the real URL. :func:`scrub` removes a URL's password from any other text
(a driver's error message) for the case where it is quoted there.
"""

from __future__ import annotations

import re
from urllib.parse import quote, quote_plus

MASK = "***"
_SECRET_QUERY = re.compile(r"password|passwd|secret|token", re.IGNORECASE)
_USERINFO = re.compile(r"(//[^/@:?#]*):[^/@?#]*@")
_BARE_USERINFO = re.compile(r"^([^/@:?#\s]*):[^/@?#\s]*@")
"""A user and password written without a scheme (``u:SECRET@host``)."""
_QUERY_SECRET = re.compile(r"([?&][^=&#]*(?:password|passwd|secret|token)[^=&#]*=)[^&#]*", re.IGNORECASE)


def display_url(url: str) -> str:
    """``url`` with its password (and any password-like query value) replaced by ``***``.

    A URL without a secret comes back unchanged; one SQLAlchemy cannot parse is masked
    by pattern, so a malformed ``--db`` in an error line shows no password either.

    Example::

        display_url("postgresql+psycopg://trl:s3cret@db/trl")  # 'postgresql+psycopg://trl:***@db/trl'
    """
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError

    try:
        parsed = make_url(url)
    except (ArgumentError, ValueError, TypeError):
        text = _USERINFO.sub(rf"\g<1>:{MASK}@", str(url))
        if "://" not in text:
            text = _BARE_USERINFO.sub(rf"\g<1>:{MASK}@", text)
        return _QUERY_SECRET.sub(rf"\g<1>{MASK}", text)
    secret_keys = [k for k in parsed.query if _SECRET_QUERY.search(k)]
    if parsed.password is None and not secret_keys:
        return url
    if secret_keys:
        parsed = parsed.update_query_dict({k: MASK for k in secret_keys})
    text = parsed.render_as_string(hide_password=True)
    return text.replace(quote_plus(MASK), MASK).replace(quote(MASK, safe=""), MASK)


def secrets_of(url: str) -> list[str]:
    """The secret strings in ``url`` (its password, password-like query values), raw and
    as they are written in the URL; empty when it has none or cannot be parsed."""
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError

    try:
        parsed = make_url(url)
    except (ArgumentError, ValueError, TypeError):
        return []
    values: list[str] = []
    if parsed.password is not None:
        values.append(str(parsed.password))
    for key, value in parsed.query.items():
        if _SECRET_QUERY.search(key):
            values.extend([value] if isinstance(value, str) else list(value))
    out: list[str] = []
    for v in values:
        for form in (v, quote(v, safe=""), quote_plus(v)):
            if form and form not in out:
                out.append(form)
    return sorted(out, key=len, reverse=True)


def scrub(text: str, url: str) -> str:
    """``text`` with every secret of ``url`` replaced by ``***`` (and the URL itself by
    :func:`display_url` of it)."""
    text = text.replace(url, display_url(url))
    for secret in secrets_of(url):
        text = text.replace(secret, MASK)
    return text
