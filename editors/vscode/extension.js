// The MDL extension: the language (highlighting and brackets come from package.json) and a
// client that starts `mdl lsp` on stdio. The server does the rest: diagnostics, formatting,
// hover, definitions and references, completion, the outline and the "run" lens.
"use strict";

const { window, workspace } = require("vscode");
const { LanguageClient } = require("vscode-languageclient/node");

let client;

function activate(context) {
  const configured = workspace.getConfiguration("mdl").get("server.command", ["mdl", "lsp"]);
  const [command, ...args] = configured.length ? configured : ["mdl", "lsp"];
  const server = { command, args };
  client = new LanguageClient("mdl", "MDL language server", { run: server, debug: server }, {
    documentSelector: [{ scheme: "file", language: "mdl" }, { scheme: "untitled", language: "mdl" }],
  });
  client.start().catch((err) => {
    window.showErrorMessage(`mdl lsp did not start (${err.message}); install it with pip install 'mdl[lsp]' ` +
      "or set mdl.server.command");
  });
  context.subscriptions.push({ dispose: () => client && client.stop() });
}

function deactivate() {
  return client ? client.stop() : undefined;
}

module.exports = { activate, deactivate };
