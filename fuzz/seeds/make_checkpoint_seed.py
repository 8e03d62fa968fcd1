"""Write checkpoint/tiny.pt: a torch.save-format zip (pickle protocol 2 + raw storages) without torch.

Two float32 tensors, one contiguous 2x3 and one strided view, under a DUET-style {'vln_bert': {'state_dict': ...}}
so that the fuzzer starts from an archive that `read_state_dict` accepts. Run: python3 make_checkpoint_seed.py
"""
import collections
import io
import pickle
import struct
import sys
import types
import zipfile

torch = types.ModuleType("torch")
utils = types.ModuleType("torch._utils")
sys.modules["torch"], sys.modules["torch._utils"] = torch, utils


class FloatStorage:
    pass


def _rebuild_tensor_v2(*args):
    raise NotImplementedError


FloatStorage.__module__ = "torch"
_rebuild_tensor_v2.__module__ = "torch._utils"
torch.FloatStorage, utils._rebuild_tensor_v2 = FloatStorage, _rebuild_tensor_v2


class Storage:
    def __init__(self, key, n):
        self.key, self.n = key, n


class Tensor:
    def __init__(self, storage, offset, size, stride):
        self.args = (storage, offset, size, stride, False, collections.OrderedDict())

    def __reduce__(self):
        return (_rebuild_tensor_v2, self.args)


class Pickler(pickle.Pickler):
    def persistent_id(self, obj):
        if isinstance(obj, Storage):
            return ("storage", FloatStorage, obj.key, "cpu", obj.n)
        return None


s0, s1 = Storage("0", 6), Storage("1", 4)
state = collections.OrderedDict(
    [("module.vln_bert.a.weight", Tensor(s0, 0, (2, 3), (3, 1))), ("module.vln_bert.b.bias", Tensor(s1, 1, (2,), (2,)))]
)
buf = io.BytesIO()
Pickler(buf, protocol=2).dump({"vln_bert": {"state_dict": state}})
with zipfile.ZipFile("checkpoint/tiny.pt", "w", zipfile.ZIP_STORED) as z:
    z.writestr("archive/data.pkl", buf.getvalue())
    z.writestr("archive/data/0", struct.pack("<6f", 1, 2, 3, 4, 5, 6))
    z.writestr("archive/data/1", struct.pack("<4f", -1, -2, -3, -4))
    z.writestr("archive/version", "3\n")

# A hostile archive for the reader's bounds test (sali-policy/tests/data/huge_shape.pt): a 6-element storage whose
# tensor claims a 2^40 x 2^30 shape (the element count overflows usize) and one claiming 2^20 x 2^20 elements.
hostile = collections.OrderedDict(
    [("a.weight", Tensor(s0, 0, (1 << 40, 1 << 30), (1 << 30, 1))), ("b.weight", Tensor(s0, 0, (1 << 20, 1 << 20), (0, 0)))]
)
for name, key in [("huge_shape.pt", "a.weight"), ("huge_count.pt", "b.weight")]:
    buf = io.BytesIO()
    Pickler(buf, protocol=2).dump({"state_dict": collections.OrderedDict([(key, hostile[key])])})
    with zipfile.ZipFile("../../sali-policy/tests/data/" + name, "w", zipfile.ZIP_STORED) as z:
        z.writestr("archive/data.pkl", buf.getvalue())
        z.writestr("archive/data/0", struct.pack("<6f", 1, 2, 3, 4, 5, 6))
