// The MDL extension: the language (highlighting and brackets come from package.json) and a
// client that starts `mdl lsp` on stdio. The server does the rest: diagnostics, formatting,
// hover, definitions and references, rename, completion, the outline, semantic tokens and
// the run and learn lenses. "MDL: Restart the language server" restarts it; a change of
// the `mdl.server.command` setting restarts it with the new command.
"use strict";

const { commands, window, workspace } = require("vscode");
const { LanguageClient } = require("vscode-languageclient/node");

const DEFAULT = ["mdl", "lsp"];
let client;

// The command as a list of words: a list as it is; a string is one program path (it may
// hold spaces), never split into characters; anything else, the default.
function serverCommand() {
  const configured = workspace.getConfiguration("mdl").get("server.command", DEFAULT);
  if (typeof configured === "string") {
    return configured.trim() ? [configured.trim(), "lsp"] : DEFAULT;
  }
  if (Array.isArray(configured) && configured.length && configured.every((w) => typeof w === "string")) {
    return configured;
  }
  return DEFAULT;
}

async function start() {
  const [command, ...args] = serverCommand();
  const server = { command, args };
  client = new LanguageClient("mdl", "MDL language server", { run: server, debug: server }, {
    documentSelector: [{ scheme: "file", language: "mdl" }, { scheme: "untitled", language: "mdl" }],
  });
  try {
    await client.start();
  } catch (err) {
    window.showErrorMessage(`mdl lsp did not start (${err.message}); install it with pip install 'mdl[lsp]' ` +
      "or set mdl.server.command");
  }
}

async function restart() {
  if (client) {
    const old = client;
    client = undefined;
    await old.stop().catch(() => undefined);
  }
  await start();
}

function activate(context) {
  context.subscriptions.push(
    commands.registerCommand("mdl.restartServer", restart),
    workspace.onDidChangeConfiguration((event) => {
      if (event.affectsConfiguration("mdl.server.command")) {
        restart();
      }
    }),
    { dispose: () => client && client.stop() },
  );
  return start();
}

function deactivate() {
  return client ? client.stop() : undefined;
}

module.exports = { activate, deactivate, serverCommand };
