import p3dof


def test_all_names_exist():
    for name in p3dof.__all__:
        assert hasattr(p3dof, name), name


def test_exception_tree():
    for e in (p3dof.GeometryError, p3dof.UnreachableError, p3dof.AssemblyError, p3dof.InvalidInputError):
        assert issubclass(e, p3dof.P3dofError)
    assert issubclass(p3dof.InvalidInputError, ValueError)
