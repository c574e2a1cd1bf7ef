; Highlights of MDL for tree-sitter (grammar.js); capture names are those Neovim, Helix and
; Zed share.  tests/test_highlighters.py checks that every keyword and operator of
; grammars/mdl.lark is captured here.

[
  "problem" "include" "const" "let" "system" "state" "input" "flow" "next" "clock" "law" "interrupt"
  "mode" "modes" "program" "cost" "learn" "simulate" "grid" "obstacle" "repeat" "in" "per" "edge"
] @keyword

["if" "then" "else"] @keyword.conditional
["and" "or" "not"] @keyword.operator
["continuous" "discrete"] @type.builtin
[(true) (false)] @boolean

(comment) @comment
(string) @string
(number) @number

(law name: (identifier) @function)
(interrupt name: (identifier) @function)
(ref name: (identifier) @function)
(mode_decl name: (identifier) @type)
(named_mode name: (identifier) @type)
(program name: (identifier) @module)
(problem name: (identifier) @module)
(const_decl name: (identifier) @constant)
(let_decl name: (identifier) @variable)
(state_decl name: (identifier) @variable)
(input_decl name: (identifier) @variable.parameter)
(family_index name: (identifier) @variable.parameter)
(flow_decl name: (identifier) @variable)
(next_decl name: (identifier) @variable)
(clock_decl name: (identifier) @variable)
(grid name: (identifier) @constant)
(obstacle name: (identifier) @constant)
(call function: (identifier) @function.call)
(clock_decl function: (identifier) @function.builtin)
(shape kind: (identifier) @function.builtin)
(setting key: (identifier) @property)
(cost_item key: (identifier) @property)
(assign name: (identifier) @variable.parameter)

["=" "+" "-" "*" "/" "^" "<" "<=" ">" ">=" "==" "!=" ".." "'"] @operator
["(" ")" "[" "]" "{" "}"] @punctuation.bracket
["," ":" "."] @punctuation.delimiter
