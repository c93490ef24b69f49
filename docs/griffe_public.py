"""A griffe extension for the API pages: `from .x import y as y` is an explicit public re-export.

kerrjax's section packages (`kerrjax._grasp`, `kerrjax._rolling`, ...) declare their public names
only by such redundant aliases, with no `__all__`. Griffe 2 treats every imported name as private
unless an extension says otherwise, so this one marks the redundant aliases public (what the
`griffe-public-redundant-alias` package does).

It also undoes one shadowing: where a package re-exports a function that has its module's name
(`from .roll import roll as roll`), griffe lets the submodule `roll` replace the alias, while at
run time the name is the function. After the package is loaded, such a member is made an alias
of the function again (every other alias is resolved first, while the submodule is still
reachable by its path).
"""

import ast
from typing import Any

import griffe


class PublicRedundantAliases(griffe.Extension):
    def __init__(self) -> None:
        super().__init__()
        self._redundant: list[tuple[griffe.Module, str, str]] = []

    def on_alias_instance(self, *, node: Any, alias: griffe.Alias, **kwargs: Any) -> None:
        if not isinstance(node, ast.ImportFrom):
            return
        for name in node.names:
            if name.asname is not None and name.asname == name.name == alias.name:
                alias.public = True
                if isinstance(alias.parent, griffe.Module):
                    self._redundant.append((alias.parent, alias.name, alias.target_path))

    def on_package(self, *, pkg: griffe.Module, **kwargs: Any) -> None:
        shadowed = [
            (mod, name, target)
            for mod, name, target in self._redundant
            if mod.path.split(".")[0] == pkg.name
            and name in mod.members
            and not mod.members[name].is_alias
            and mod.members[name].is_module
        ]
        if not shadowed:
            return
        _resolve_all(pkg)
        for mod, name, _target in shadowed:
            submodule = mod.members[name]
            obj = submodule.members.get(name)
            if obj is None:
                continue
            if obj.is_alias:
                obj = obj.final_target
            alias = griffe.Alias(name, obj, parent=mod)
            alias.public = True
            mod.set_member(name, alias)


def _resolve_all(obj: griffe.Object) -> None:
    """Resolve every alias under `obj` (so that none needs a path through a shadowed module)."""
    for member in list(obj.members.values()):
        if member.is_alias:
            try:
                _ = member.final_target
            except (griffe.AliasResolutionError, griffe.CyclicAliasError):
                pass
        elif member.is_module or member.is_class:
            _resolve_all(member)
