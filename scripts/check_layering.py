#!/usr/bin/env python3
"""Fails when an include goes against the layering the build declares.

The modules and their allowed dependencies are read from the nanotune_add_module(...)
calls in the CMakeLists.txt files (NAME, DIR, PUBLIC_DEPS, PRIVATE_DEPS). A source file
of module M may include headers of M and of the modules M depends on, directly or
transitively; never the internal/ headers of another module. apps/ may include every
module but no internals. The declared graph itself must be acyclic and follow the
design's order (lcm_types, core, quant, gapmodel, services, apps).

usage: check_layering.py SOURCE_DIR
"""
import os
import re
import sys

ORDER = ["util", "nn", "geometry", "data", "sim", "train", "report", "experiments",
         "quant_int", "quant", "gapmodel", "services"]
CALL = re.compile(r"nanotune_add_module\((.*?)\)", re.S)
INCLUDE = re.compile(r'^\s*#\s*include\s+"([^"]+)"', re.M)


def read_modules(root):
    modules = {}  # name -> (dir relative to root, set of deps)
    for folder, _, files in os.walk(root):
        if "CMakeLists.txt" not in files or "/build" in folder or "/." in folder:
            continue
        text = open(os.path.join(folder, "CMakeLists.txt")).read()
        for call in CALL.findall(text):
            words = call.split()
            args, key = {}, None
            for word in words:
                if word in ("NAME", "DIR", "SOURCES", "PUBLIC_DEPS", "PRIVATE_DEPS"):
                    key = word
                    args.setdefault(key, [])
                elif key:
                    args[key].append(word)
            name = args["NAME"][0]
            directory = args.get("DIR", ["${CMAKE_CURRENT_SOURCE_DIR}"])[0]
            directory = directory.replace("${CMAKE_CURRENT_SOURCE_DIR}", folder)
            deps = set()
            for dep in args.get("PUBLIC_DEPS", []) + args.get("PRIVATE_DEPS", []):
                m = re.fullmatch(r"(?:nanotune::|nanotune_)(\w+)", dep)
                if m and m.group(1) not in ("flags", "lcm_types"):
                    deps.add(m.group(1))
            modules[name] = (os.path.relpath(directory, root), deps)
    return modules


def closure(modules, name, seen=None):
    seen = set() if seen is None else seen
    for dep in modules[name][1]:
        if dep not in seen:
            seen.add(dep)
            if dep in modules:
                closure(modules, dep, seen)
    return seen


def main():
    root = os.path.abspath(sys.argv[1] if len(sys.argv) > 1 else ".")
    modules = read_modules(root)
    problems = []
    rank = {name: i for i, name in enumerate(ORDER)}
    for name, (_, deps) in modules.items():
        if name not in rank:
            problems.append(f"module {name} has no place in the layering order of {__file__}")
            continue
        for dep in deps:
            if dep not in modules:
                problems.append(f"module {name} depends on unknown module {dep}")
            elif rank.get(dep, len(ORDER)) >= rank[name]:
                problems.append(f"module {name} depends on {dep}, which is not below it")
        if name in closure(modules, name):
            problems.append(f"module {name} depends on itself (a cycle)")
    # longest directory first, so core/nn/x belongs to nn, quant/int/x to quant_int
    by_dir = sorted(((d, n) for n, (d, _) in modules.items()), key=lambda x: -len(x[0]))

    def module_of(path):
        for directory, name in by_dir:
            if path == directory or path.startswith(directory + "/"):
                return name
        return None

    checked = 0
    for top in ["core", "quant", "gapmodel", "services", "apps"]:
        for folder, _, files in os.walk(os.path.join(root, top)):
            for file in files:
                if not file.endswith((".h", ".cc")):
                    continue
                path = os.path.relpath(os.path.join(folder, file), root)
                owner = "apps" if path.startswith("apps/") else module_of(path)
                if owner is None:
                    problems.append(f"{path} belongs to no module of the build")
                    continue
                allowed = set(modules) if owner == "apps" else closure(modules, owner) | {owner}
                text = open(os.path.join(folder, file), errors="replace").read()
                for include in INCLUDE.findall(text):
                    target = module_of(include)
                    if target is None:
                        continue  # generated headers, or not a module's
                    checked += 1
                    if "/internal/" in include and target != owner:
                        problems.append(f"{path} includes {include}: an internal header of {target}")
                    elif target not in allowed:
                        problems.append(f"{path} ({owner}) includes {include} ({target}): "
                                        f"{owner} does not depend on {target}")
    for problem in problems:
        print("layering:", problem)
    print(f"layering: {len(modules)} modules, {checked} includes checked, {len(problems)} problems")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
