"""Message definitions pvreplay ships for the field platforms it reads (package data, no code).

``<package>/msg/<Name>.msg`` as the platforms publish them; a package whose layout changed
between releases keeps its other layouts in ``releases/<platform>-<release>/<package>/msg``.
``SOURCES.md`` names the repository, path and commit of every file; ``io.messages.msgpath``
finds them.
"""
