"""The MDL language server (``mdl lsp``): diagnostics, formatting, hover, definitions and
references, completion, the outline, run and learn lenses, for any editor that speaks LSP.

The server (server.py) needs pygls, the ``lsp`` extra; the rest imports only lsprotocol
and mdl, and nothing outside this package imports it but the ``mdl lsp`` command.
"""
