"""Generates the small real ONNX models the tests run through onnxruntime (opset 17), with
known outputs. Run: python scripts/make_test_models.py  (needs `pip install onnx`).

yolo_test.onnx: the YOLO-family export signature, input `images` float32 [1,3,64,64],
output `output` float32 [1,4,85] (cx, cy, w, h, objectness, 80 COCO class scores, in the
64x64 letterboxed frame). The output is constant + 0 * sum(images), so the input is really
consumed and the rows are known:
  0: couch (57) box centre (32,32) size 20x10, objectness 0.9
  1: couch, the same box one pixel to the right, objectness 0.8 (NMS removes it)
  2: person (0) at (10,10) 8x8, objectness 0.95 (not a target category)
  3: chair (56) objectness 0.1 (below the confidence threshold)
"""
import numpy as np
import onnx
from onnx import TensorProto, helper

rows = np.zeros((1, 4, 85), dtype=np.float32)
def row(i, cx, cy, w, h, obj, cls):
    rows[0, i, :5] = [cx, cy, w, h, obj]
    rows[0, i, 5 + cls] = 1.0
row(0, 32, 32, 20, 10, 0.9, 57)
row(1, 33, 32, 20, 10, 0.8, 57)
row(2, 10, 10, 8, 8, 0.95, 0)
row(3, 50, 50, 6, 6, 0.1, 56)

const = helper.make_node("Constant", [], ["rows"], value=helper.make_tensor("rows_v", TensorProto.FLOAT, rows.shape, rows.flatten()))
zero = helper.make_node("Constant", [], ["zero"], value=helper.make_tensor("zero_v", TensorProto.FLOAT, [], [0.0]))
total = helper.make_node("ReduceSum", ["images"], ["total"], keepdims=0)
scaled = helper.make_node("Mul", ["total", "zero"], ["scaled"])
out = helper.make_node("Add", ["rows", "scaled"], ["output"])
graph = helper.make_graph(
    [const, zero, total, scaled, out], "yolo_test",
    [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, 64, 64])],
    [helper.make_tensor_value_info("output", TensorProto.FLOAT, [1, 4, 85])],
)
model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], producer_name="histnav")
model.ir_version = 8
onnx.checker.check_model(model)
onnx.save(model, "tests/models/yolo_test.onnx")
print("wrote tests/models/yolo_test.onnx")
