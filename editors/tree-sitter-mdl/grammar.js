// A tree-sitter grammar of MDL, for editors that highlight with tree-sitter (Neovim, Helix,
// Zed, Emacs 29's treesit).  It follows grammars/mdl.lark, the one grammar of the language:
// the same statements, the same precedence (or < and < not < comparison < + - < * / <
// unary - < ^ < postfix).  tests/test_highlighters.py keeps its keywords and operators in
// step with the Lark grammar's terminals.  Generate the parser with `tree-sitter generate`.

const sep1 = (rule, separator) => seq(rule, repeat(seq(separator, rule)));

const PREC = { cond: 1, or: 2, and: 3, not: 4, compare: 5, sum: 6, product: 7, unary: 8, power: 9, postfix: 10 };

module.exports = grammar({
  name: "mdl",

  extras: ($) => [/[ \t\f\r\n]+/, $.comment],
  word: ($) => $.identifier,

  rules: {
    source_file: ($) => repeat($._item),

    _item: ($) => choice($.problem, $.include, $.const_decl, $.let_decl, $.system, $.law, $.interrupt, $.mode_decl,
      $.modes_decl, $.program, $.cost, $.settings, $.grid, $.obstacle),

    problem: ($) => seq("problem", field("name", $.identifier)),
    include: ($) => seq("include", field("path", $.string)),
    const_decl: ($) => seq("const", field("name", $.identifier), "=", $._expr),
    let_decl: ($) => seq("let", field("name", $.identifier), "=", $._expr),

    // ---- the dynamical system
    system: ($) => seq("system", field("kind", choice("continuous", "discrete")), "{", repeat($._sys_item), "}"),
    _sys_item: ($) => choice($.state_decl, $.input_decl, $.flow_decl, $.next_decl, $.clock_decl),
    state_decl: ($) => seq("state", field("name", $.identifier), optional($.size), "=", $._expr),
    input_decl: ($) => prec.right(seq("input", field("name", $.identifier), optional($.size))),
    size: ($) => seq("[", $._expr, "]"),
    flow_decl: ($) => seq("flow", field("name", $.identifier), "'", "=", $._expr),
    next_decl: ($) => seq("next", field("name", $.identifier), "=", $._expr),
    clock_decl: ($) => seq("clock", field("name", $.identifier), "=", field("function", $.identifier),
      "(", $.args, ")"),

    // ---- feedback laws, interrupts, modes
    law: ($) => seq("law", field("name", $.identifier), optional($.family), ":", sep1($.assign, ",")),
    assign: ($) => seq(field("name", $.identifier), "=", $._expr),
    family: ($) => seq("[", sep1($.family_index, ","), "]"),
    family_index: ($) => seq(field("name", $.identifier), "in", $._expr, "..", $._expr),
    interrupt: ($) => seq("interrupt", field("name", $.identifier), optional($.family), optional("edge"), ":",
      $._expr),
    mode_decl: ($) => seq("mode", field("name", $.identifier), "=", $.pair),
    modes_decl: ($) => seq("modes", sep1(choice($.pair, $.product), ",")),
    product: ($) => seq("{", $.refs, "}", "*", "{", $.refs, "}"),
    refs: ($) => sep1($.ref, ","),
    pair: ($) => seq("(", $.ref, ",", $.ref, ")"),
    ref: ($) => prec.right(seq(field("name", $.identifier),
      optional(seq("[", sep1(choice($._expr, $.range), ","), "]")))),
    range: ($) => seq($._expr, "..", $._expr),
    program: ($) => prec.right(seq("program", field("name", $.identifier), "=", repeat($._prog_item))),
    _prog_item: ($) => choice($.pair, $.named_mode, $.repeat),
    named_mode: ($) => field("name", $.identifier),
    repeat: ($) => seq("repeat", $._expr, "{", repeat($._prog_item), "}"),

    // ---- cost, settings, worlds (a block's items may be separated by commas)
    cost: ($) => seq("cost", "{", repeat(seq($.cost_item, optional(","))), "}"),
    cost_item: ($) => seq(field("key", choice($.identifier, alias("mode", $.identifier))), ":", $._expr,
      optional(seq("per", choice($.identifier, alias("mode", $.identifier))))),
    settings: ($) => seq(field("kind", choice("learn", "simulate")), "{", repeat(seq($.setting, optional(","))),
      "}"),
    setting: ($) => seq(field("key", $.identifier), ":", choice($._expr, $.string)),
    grid: ($) => seq("grid", field("name", $.identifier), "=", "[", sep1($.string, ","), optional(","), "]"),
    obstacle: ($) => prec.right(seq("obstacle", field("name", $.identifier), "=", sep1($.shape, ","))),
    shape: ($) => seq(field("kind", $.identifier), "(", $.args, ")"),

    // ---- expressions
    _expr: ($) => choice($.conditional, $.binary_expression, $.unary_expression, $.index_expression,
      $.attribute, $.call, $.vector, $.parenthesized, $.number, $.true, $.false, $.identifier),
    conditional: ($) => prec.right(PREC.cond, seq("if", $._expr, "then", $._expr, "else", $._expr)),
    binary_expression: ($) => choice(
      prec.left(PREC.or, seq($._expr, "or", $._expr)),
      prec.left(PREC.and, seq($._expr, "and", $._expr)),
      ...["<", "<=", ">", ">=", "==", "!="].map((op) => prec.left(PREC.compare, seq($._expr, op, $._expr))),
      ...["+", "-"].map((op) => prec.left(PREC.sum, seq($._expr, op, $._expr))),
      ...["*", "/"].map((op) => prec.left(PREC.product, seq($._expr, op, $._expr))),
      prec.right(PREC.power, seq($._expr, "^", $._expr)),
    ),
    unary_expression: ($) => choice(prec(PREC.not, seq("not", $._expr)), prec(PREC.unary, seq("-", $._expr))),
    index_expression: ($) => prec(PREC.postfix, seq($._expr, "[", sep1(choice($._expr, $.range), ","), "]")),
    attribute: ($) => prec(PREC.postfix, seq($._expr, ".", $.identifier)),
    call: ($) => prec(PREC.postfix, seq(field("function", $.identifier), "(", optional($.args), ")")),
    vector: ($) => seq("[", optional($.args), "]"),
    parenthesized: ($) => seq("(", $._expr, ")"),
    args: ($) => seq(sep1($._expr, ","), optional(",")),

    true: (_) => "true",
    false: (_) => "false",
    identifier: (_) => /[A-Za-z_][A-Za-z0-9_]*/,
    number: (_) => /[0-9]+(\.[0-9]+)?([eE][+-]?[0-9]+)?/,
    string: (_) => /"[^"\n]*"/,
    comment: (_) => token(seq("//", /[^\n]*/)),
  },
});
