"""What a class's Google-style docstring says about its attributes (one place for docs that
are also shown elsewhere: the layout file's JSON schema takes the parameter records' own)."""

from __future__ import annotations

import inspect


def attribute_docs(cls: type) -> dict[str, str]:
    """The entries of the ``Attributes:`` section of ``cls``'s docstring.

    An entry is ``name: text`` (indented under the heading; its continuation lines indented
    further); ``a, b: text`` gives ``a`` and ``b`` the same text. The section ends at the next
    unindented line.

    Returns:
        ``name -> text``, each text on one line (whitespace collapsed), in docstring order.

    >>> class P:
    ...     '''A record.
    ...
    ...     Attributes:
    ...         x_m, y_m: Position, metres from the
    ...             origin.
    ...         t_s: Time.
    ...     '''
    >>> attribute_docs(P)
    {'x_m': 'Position, metres from the origin.', 'y_m': 'Position, metres from the origin.', 't_s': 'Time.'}
    """  # noqa: E501
    lines = (inspect.getdoc(cls) or "").splitlines()
    if "Attributes:" not in lines:
        return {}
    out: dict[str, str] = {}
    names: list[str] = []
    text: list[str] = []

    def flush() -> None:
        out.update(dict.fromkeys(names, " ".join(" ".join(text).split())))

    entry_indent: int | None = None
    for line in lines[lines.index("Attributes:") + 1 :]:
        body = line.strip()
        if not body:
            continue
        indent = len(line) - len(line.lstrip())
        if indent == 0:
            break
        entry_indent = indent if entry_indent is None else entry_indent
        if indent <= entry_indent:
            flush()
            head, _, rest = body.partition(":")
            names, text = [n.strip() for n in head.split(",")], [rest]
        else:
            text.append(body)
    flush()
    return out
