"""Write a unified diff that 'adds' the named functions of a Python file, so that `mutmut run --use-patch-file`
mutates only those functions (mutmut 2 mutates the lines a patch adds).

    python patch_for.py FILE name1,name2 > target.patch    ("*" for every function)
"""
import ast
import difflib
import sys

path, names = sys.argv[1], sys.argv[2].split(",")
src = open(path).read().splitlines(keepends=True)
keep = set()
for node in ast.walk(ast.parse("".join(src))):
    if isinstance(node, (ast.FunctionDef, ast.ClassDef)) and (names == ["*"] or node.name in names):
        keep.update(range(node.lineno, node.end_lineno + 1))
before = [line for i, line in enumerate(src, 1) if i not in keep]
sys.stdout.writelines(difflib.unified_diff(before, src, fromfile=path, tofile=path))
