" Vim syntax file for MDL, multi-modal control programs (mdl, the language of grammars/mdl.lark).
" Copy editors/vim/{syntax,ftdetect,ftplugin} into ~/.vim/ (or ~/.config/nvim/).
" tests/test_highlighters.py keeps the keywords here in step with the Lark grammar's.

if exists("b:current_syntax")
  finish
endif

syn keyword mdlStatement problem include const let system law interrupt mode modes program cost learn simulate grid obstacle
syn keyword mdlDeclare state input flow next clock
syn keyword mdlKeyword in per edge repeat
syn keyword mdlConditional if then else
syn keyword mdlOperatorWord and or not
syn keyword mdlType continuous discrete
syn keyword mdlBoolean true false
syn keyword mdlBuiltin sin cos tan exp log sqrt tanh abs sign floor ceil atan2 min max norm dot clamp sum inside clearance
syn keyword mdlBuiltin rect polygon circle distance t steps dist

syn match mdlDeclared "\%(\<\%(law\|interrupt\|mode\|program\|const\|let\|grid\|obstacle\)\s\+\)\@<=\<[A-Za-z_][A-Za-z0-9_]*\>"
syn match mdlNumber "\<\d\+\%(\.\d\+\)\=\%([eE][+-]\=\d\+\)\=\>"
syn match mdlOperator "[-+*/^<>=!']\|\.\."
syn region mdlString start=+"+ end=+"+ oneline
syn keyword mdlTodo TODO FIXME XXX contained
syn match mdlComment "//.*$" contains=mdlTodo

hi def link mdlStatement Statement
hi def link mdlDeclare Keyword
hi def link mdlKeyword Keyword
hi def link mdlConditional Conditional
hi def link mdlOperatorWord Operator
hi def link mdlType Type
hi def link mdlBoolean Boolean
hi def link mdlBuiltin Function
hi def link mdlDeclared Identifier
hi def link mdlNumber Number
hi def link mdlOperator Operator
hi def link mdlString String
hi def link mdlTodo Todo
hi def link mdlComment Comment

let b:current_syntax = "mdl"
