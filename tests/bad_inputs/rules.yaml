# Rule text (loader: rules -> FuzzyController over inputs d1, d2 {LOW, HIGH} and output left {VL, H}).
cases:
  - {id: unknown-input, kind: file, loader: rules, content: "IF d3 IS LOW THEN left IS VL", error: RuleSyntaxError, match: "line 1, column 4: unknown input 'd3' \\(allowed: d1, d2\\)"}
  - {id: unknown-set, kind: file, loader: rules, content: "IF d1 IS MEDIUM THEN left IS VL", error: RuleSyntaxError, match: "no set 'MEDIUM' \\(allowed: LOW, HIGH\\)"}
  - {id: missing-then, kind: file, loader: rules, content: "IF d1 IS LOW left IS VL", error: RuleSyntaxError, match: "expected 'AND' or 'THEN', found 'left'"}
  - {id: weight-above-one, kind: file, loader: rules, content: "IF d1 IS LOW THEN left IS VL WITH 1.5", error: RuleSyntaxError, match: "weight 1.5 is not in \\[0, 1\\]"}
  - {id: mixed-consequents, kind: file, loader: rules, content: "IF d1 IS LOW THEN left IS VL\nIF d1 IS HIGH THEN left IS 0.5", error: RuleSyntaxError, match: "line 2, column 28: mixing numeric and named"}
  - {id: trailing-garbage, kind: file, loader: rules, content: "IF d1 IS LOW THEN left IS VL $", error: RuleSyntaxError, match: "unexpected '\\$' after the rule"}
  - {id: stray-character, kind: file, loader: rules, content: "IF d1 IS @ THEN left IS VL", error: RuleSyntaxError, match: "unexpected character '@'"}
  - {id: no-if, kind: file, loader: rules, content: "d1 IS LOW THEN left IS VL", error: RuleSyntaxError, match: "expected 'IF', found 'd1'"}
  - {id: input-twice, kind: file, loader: rules, content: "IF d1 IS LOW AND d1 IS HIGH THEN left IS VL", error: RuleSyntaxError, match: "input 'd1' appears twice in this rule"}
  - {id: no-consequent, kind: file, loader: rules, content: "IF d1 IS LOW THEN", error: RuleSyntaxError, match: "expected an output name, found end of line"}
  - {id: only-comments, kind: file, loader: rules, content: "# nothing here\n\n", error: RuleSyntaxError, match: "no rules found"}
  - {id: python-code, kind: file, loader: rules, content: "IF __import__('os').system('touch @MARKER@') IS LOW THEN left IS VL", error: RuleSyntaxError, match: "unknown input '__import__'|unexpected character"}
  - id: parse-rules-x-and-X
    kind: python
    code: "from fuzzyrl import Variable, parse_rules, triangle\nv = [Variable(n, [triangle('lo', 0, 0, 1)], (0, 1)) for n in ('x', 'X')]\nparse_rules('IF X IS lo THEN left IS H', v, sample.outputs())"
    error: ValueError
    match: "duplicate input names \\['X', 'x'\\]: names are case-insensitive in rule text"
