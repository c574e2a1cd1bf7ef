;;; mdl-mode.el --- Major mode for MDL, multi-modal control programs  -*- lexical-binding: t -*-

;; Version: 0.1.0
;; Package-Requires: ((emacs "26.1"))
;; Keywords: languages

;;; Commentary:

;; Highlighting (font-lock), `//' comments, and the mdl language server through eglot
;; (Emacs 29 has eglot built in): put this file on `load-path' and
;;
;;   (require 'mdl-mode)
;;   (add-hook 'mdl-mode-hook #'eglot-ensure)   ; diagnostics, hover, rename, ...
;;
;; tests/test_highlighters.py keeps the keywords here in step with grammars/mdl.lark.

;;; Code:

(defconst mdl-keywords
  '("problem" "include" "const" "let" "system" "state" "input" "flow" "next" "clock" "law" "interrupt"
    "mode" "modes" "program" "cost" "learn" "simulate" "grid" "obstacle" "repeat" "in" "per" "edge"
    "if" "then" "else" "and" "or" "not")
  "The keywords of MDL.")

(defconst mdl-constants '("true" "false" "continuous" "discrete")
  "The words of MDL that are values.")

(defconst mdl-builtins
  '("sin" "cos" "tan" "exp" "log" "sqrt" "tanh" "abs" "sign" "floor" "ceil" "atan2" "min" "max" "norm"
    "dot" "clamp" "sum" "inside" "clearance" "rect" "polygon" "circle" "distance" "t" "steps" "dist")
  "The built-in functions and clocks of MDL.")

(defconst mdl--name "\\_<[A-Za-z_][A-Za-z0-9_]*\\_>")

(defvar mdl-font-lock-keywords
  `((,(regexp-opt mdl-keywords 'symbols) . font-lock-keyword-face)
    (,(regexp-opt mdl-constants 'symbols) . font-lock-constant-face)
    (,(regexp-opt mdl-builtins 'symbols) . font-lock-builtin-face)
    (,(concat "\\_<\\(?:law\\|interrupt\\)\\s-+\\(" mdl--name "\\)") 1 font-lock-function-name-face)
    (,(concat "\\_<\\(?:mode\\|program\\|problem\\)\\s-+\\(" mdl--name "\\)") 1 font-lock-type-face)
    (,(concat "\\_<\\(?:const\\|let\\|state\\|input\\|clock\\|grid\\|obstacle\\)\\s-+\\(" mdl--name "\\)")
     1 font-lock-variable-name-face)
    ("\\_<[0-9]+\\(?:\\.[0-9]+\\)?\\(?:[eE][+-]?[0-9]+\\)?\\_>" . font-lock-constant-face))
  "What `mdl-mode' highlights.")

(defvar mdl-mode-syntax-table
  (let ((table (make-syntax-table)))
    (modify-syntax-entry ?/ ". 12" table)  ; // starts a comment
    (modify-syntax-entry ?\n ">" table)    ; the end of the line ends it
    (modify-syntax-entry ?_ "_" table)
    (modify-syntax-entry ?' "." table)     ; x' is the state x and a prime
    (modify-syntax-entry ?\" "\"" table)
    table)
  "Syntax table of `mdl-mode'.")

;;;###autoload
(define-derived-mode mdl-mode prog-mode "MDL"
  "Major mode for MDL files (multi-modal control programs)."
  :syntax-table mdl-mode-syntax-table
  (setq-local comment-start "// ")
  (setq-local comment-end "")
  (setq-local comment-start-skip "//+\\s-*")
  (setq-local font-lock-defaults '(mdl-font-lock-keywords)))

;;;###autoload
(add-to-list 'auto-mode-alist '("\\.mdl\\'" . mdl-mode))

(with-eval-after-load 'eglot
  (add-to-list 'eglot-server-programs '(mdl-mode "mdl" "lsp")))

(provide 'mdl-mode)
;;; mdl-mode.el ends here
