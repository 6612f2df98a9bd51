"""The export as one PLCopen TC6 XML v2.01 project (``fieldplc export-st --plcopen FILE``).

Every data type and POU of the ST export, from the same records (host/st/translate.py): the
declarations as ``interface`` variable lists with their types, addresses and initial values,
the bodies as ST text. OpenPLC Editor, Beremiz and CODESYS import this form. Written with lxml.
"""

from __future__ import annotations

import datetime as _dt

from lxml import etree

from plc.decl import Array, IecType

__all__ = ["NS", "build", "write", "read_back"]

NS = "http://www.plcopen.org/xml/tc6_0201"
XHTML = "http://www.w3.org/1999/xhtml"
_SECTIONS = {"VAR_INPUT": "inputVars", "VAR_OUTPUT": "outputVars", "VAR": "localVars",
             "VAR_TEMP": "tempVars", "VAR CONSTANT": "localVars",
             "VAR_OUTPUT RETAIN": "outputVars", "VAR RETAIN": "localVars"}
_KINDS = {"FUNCTION": "function", "FUNCTION_BLOCK": "functionBlock", "PROGRAM": "program"}


def _e(parent, tag, **attrs):
    el = etree.SubElement(parent, f"{{{NS}}}{tag}")
    for k, v in attrs.items():
        el.set(k, str(v))
    return el


def _type(parent, t) -> None:
    from host.st.translate import type_name
    if isinstance(t, IecType):
        _e(parent, t.name)
    elif isinstance(t, Array):
        arr = _e(parent, "array")
        _e(arr, "dimension", lower=t.lo, upper=t.hi)
        _type(_e(arr, "baseType"), t.elem)
    else:
        _e(parent, "derived", name=type_name(t))


def _value(parent, t, v) -> None:
    """An initialValue element (simpleValue, or arrayValue with repetitions)."""
    from host.st.translate import _fmt_value
    iv = _e(parent, "initialValue")
    if isinstance(t, Array):
        av = _e(iv, "arrayValue")
        i = 0
        while i < len(v):
            j = i
            while j < len(v) and v[j] == v[i]:
                j += 1
            val = _e(av, "value", **({"repetitionValue": j - i} if j - i > 1 else {}))
            _e(val, "simpleValue", value=_fmt_value(t.elem, v[i]))
            i = j
    else:
        _e(iv, "simpleValue", value=_fmt_value(t, v))


def _variable(parent, var, constant: bool) -> None:
    attrs = {"name": var.name}
    if var.address:
        attrs["address"] = var.address
    el = _e(parent, "variable", **attrs)
    _type(_e(el, "type"), var.type)
    has_init = var.init_text() if not constant else True
    if has_init and var.value is not None:
        _value(el, var.type, var.value)
    if var.comment:
        doc = _e(el, "documentation")
        etree.SubElement(doc, f"{{{XHTML}}}p").text = var.comment


def build(when: _dt.datetime | None = None) -> etree._ElementTree:
    """The whole export as a TC6 XML tree."""
    from host import __version__
    from host.st.translate import records

    types, pous = records()
    when = when or _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0)
    stamp = when.strftime("%Y-%m-%dT%H:%M:%S")
    root = etree.Element(f"{{{NS}}}project", nsmap={None: NS, "xhtml": XHTML})
    _e(root, "fileHeader", companyName="fieldplc", productName="fieldplc",
       productVersion=__version__, creationDateTime=stamp)
    ch = _e(root, "contentHeader", name="fieldplc", modificationDateTime=stamp)
    ci = _e(ch, "coordinateInfo")
    for lang in ("fbd", "ld", "sfc"):
        _e(_e(ci, lang), "scaling", x=1, y=1)
    tys = _e(root, "types")
    dts = _e(tys, "dataTypes")
    for t in types:
        dt = _e(dts, "dataType", name=t.name)
        st = _e(_e(dt, "baseType"), "struct")
        for f in t.fields:
            _variable(st, f, constant=False)
    pel = _e(tys, "pous")
    for p in pous:
        pou = _e(pel, "pou", name=p.name, pouType=_KINDS[p.kind])
        itf = _e(pou, "interface")
        if p.ret is not None:
            _type(_e(itf, "returnType"), p.ret)
        for kw, vs in p.blocks:
            block = _e(itf, _SECTIONS[kw], **({"constant": "true"} if kw == "VAR CONSTANT"
                                               else {"retain": "true"} if kw.endswith(" RETAIN")
                                               else {}))
            for v in vs:
                _variable(block, v, constant=kw == "VAR CONSTANT")
        body = _e(_e(pou, "body"), "ST")
        etree.SubElement(body, f"{{{XHTML}}}p").text = etree.CDATA("\n".join(p.body))
        if p.doc:
            doc = _e(pou, "documentation")
            etree.SubElement(doc, f"{{{XHTML}}}p").text = p.doc
    inst = _e(root, "instances")
    cfgs = _e(inst, "configurations")
    cfg = _e(cfgs, "configuration", name="Config0")
    res = _e(cfg, "resource", name="Res0")
    for p in pous:
        if p.kind == "PROGRAM":
            task = _e(res, "task", name=f"{p.name}Task", interval="T#10ms", priority=1)
            _e(task, "pouInstance", name=f"{p.name}Inst", typeName=p.name)
    return etree.ElementTree(root)


def write(path: str) -> None:
    build().write(path, xml_declaration=True, encoding="utf-8", pretty_print=True)


def _st_type(t) -> str:
    """The ST spelling of a <type> element's content."""
    el = t[0]
    tag = etree.QName(el).localname
    if tag == "derived":
        return el.get("name")
    if tag == "array":
        dim = el.find(f"{{{NS}}}dimension")
        base = el.find(f"{{{NS}}}baseType")
        return f"ARRAY[{dim.get('lower')}..{dim.get('upper')}] OF {_st_type(base)}"
    return tag


def _st_init(var) -> str:
    iv = var.find(f"{{{NS}}}initialValue")
    if iv is None:
        return ""
    sv = iv.find(f"{{{NS}}}simpleValue")
    if sv is not None:
        return f" := {sv.get('value')}"
    parts = []
    for val in iv.find(f"{{{NS}}}arrayValue"):
        lit = val.find(f"{{{NS}}}simpleValue").get("value")
        n = val.get("repetitionValue")
        parts.append(f"{n}({lit})" if n else lit)
    return " := [" + ", ".join(parts) + "]"


def read_back(path: str) -> dict:
    """{POU name: (kind, declaration lines, body)} and {type: field lines} from a written
    project, spelled as the ST export spells them (comments left out)."""
    tree = etree.parse(path)
    ns = {"p": NS, "x": XHTML}
    kinds = {v: k for k, v in _KINDS.items()}
    sections = {"inputVars": "VAR_INPUT", "outputVars": "VAR_OUTPUT", "localVars": "VAR",
                "tempVars": "VAR_TEMP"}
    pous = {}
    for pou in tree.iterfind(".//p:pous/p:pou", ns):
        lines = []
        for block in pou.find("p:interface", ns):
            tag = etree.QName(block).localname
            if tag == "returnType":
                continue
            kw = "VAR CONSTANT" if block.get("constant") == "true" else sections[tag]
            if block.get("retain") == "true":
                kw += " RETAIN"
            lines.append(kw)
            for v in block.iterfind("p:variable", ns):
                at = f" AT {v.get('address')}" if v.get("address") else ""
                lines.append(f"    {v.get('name')}{at} : {_st_type(v.find('p:type', ns))}"
                             f"{_st_init(v)};")
            lines.append("END_VAR")
        ret = pou.find("p:interface/p:returnType", ns)
        body = pou.find("p:body/p:ST/x:p", ns).text or ""
        pous[pou.get("name")] = (kinds[pou.get("pouType")],
                                 None if ret is None else _st_type(ret), lines, body)
    types = {}
    for dt in tree.iterfind(".//p:dataTypes/p:dataType", ns):
        types[dt.get("name")] = [
            f"    {v.get('name')} : {_st_type(v.find('p:type', ns))}{_st_init(v)};"
            for v in dt.iterfind("p:baseType/p:struct/p:variable", ns)]
    return {"pous": pous, "types": types}
