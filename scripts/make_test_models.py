"""Generates the small real ONNX models the tests run through onnxruntime (opset 17), with
known outputs, into tests/models/. Run: python scripts/make_test_models.py (needs
`pip install onnx numpy`); .ci/run runs it and checks the committed files are what it writes.

Each model has exactly the signature of the real export it stands for and computes a
simple known function of all of its inputs, so pre- and post-processing are checked
numerically (the comments above each model give the function).

yolo_test.onnx: the YOLO-family export signature, input `images` float32 [1,3,64,64],
output `output` float32 [1,5,85] (cx, cy, w, h, objectness, 80 COCO class scores, in the
64x64 letterboxed frame). Rows 0-3 are constant; row 4's objectness is the RED channel of
the centre pixel, images[0, 0, 32, 32], so a swapped channel order or a missing /255 shows
in the detections (1.0 for a pure red frame read as RGB in [0, 1]):
  0: couch (57) box centre (32,32) size 20x10, objectness 0.9
  1: couch, the same box one pixel to the right, objectness 0.8 (NMS removes it)
  2: person (0) at (10,10) 8x8, objectness 0.95 (not a target category)
  3: chair (56) objectness 0.1 (below the confidence threshold)
  4: tv (62) box centre (20,30) size 8x8, objectness 0.9 x red
"""
import numpy as np
import onnx
from onnx import TensorProto, helper

rows = np.zeros((1, 5, 85), dtype=np.float32)
def row(i, cx, cy, w, h, obj, cls):
    rows[0, i, :5] = [cx, cy, w, h, obj]
    rows[0, i, 5 + cls] = 1.0
row(0, 32, 32, 20, 10, 0.9, 57)
row(1, 33, 32, 20, 10, 0.8, 57)
row(2, 10, 10, 8, 8, 0.95, 0)
row(3, 50, 50, 6, 6, 0.1, 56)
row(4, 20, 30, 8, 8, 0.0, 62)

# Row 4's objectness: a mask scaled by the centre pixel's red value.
red_mask = np.zeros((1, 5, 85), dtype=np.float32)
red_mask[0, 4, 4] = 0.9
const = helper.make_node("Constant", [], ["rows"], value=helper.make_tensor("rows_v", TensorProto.FLOAT, rows.shape, rows.flatten()))
mask = helper.make_node("Constant", [], ["mask"], value=helper.make_tensor("mask_v", TensorProto.FLOAT, red_mask.shape, red_mask.flatten()))
starts = helper.make_node("Constant", [], ["starts"], value=helper.make_tensor("starts_v", TensorProto.INT64, [4], [0, 0, 32, 32]))
ends = helper.make_node("Constant", [], ["ends"], value=helper.make_tensor("ends_v", TensorProto.INT64, [4], [1, 1, 33, 33]))
one = helper.make_node("Constant", [], ["one"], value=helper.make_tensor("one_v", TensorProto.INT64, [1], [1]))
pixel = helper.make_node("Slice", ["images", "starts", "ends"], ["pixel4"])
flat = helper.make_node("Reshape", ["pixel4", "one"], ["red"])
scaled = helper.make_node("Mul", ["mask", "red"], ["scaled"])
out = helper.make_node("Add", ["rows", "scaled"], ["output"])
graph = helper.make_graph(
    [const, mask, starts, ends, one, pixel, flat, scaled, out], "yolo_test",
    [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, 64, 64])],
    [helper.make_tensor_value_info("output", TensorProto.FLOAT, [1, 5, 85])],
)
yolo = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], producer_name="histnav")


def save(model, path):
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, path)
    print("wrote", path)


def const(name, array):
    array = np.asarray(array, dtype=np.float32)
    return helper.make_node("Constant", [], [name], value=helper.make_tensor(name + "_v", TensorProto.FLOAT, array.shape, array.flatten()))


def ints(name, values):
    return helper.make_node("Constant", [], [name], value=helper.make_tensor(name + "_v", TensorProto.INT64, [len(values)], values))


def opset(graph):
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], producer_name="histnav")


# sam_encoder_test.onnx: Mobile-SAM's encoder signature at S = 64: input `image` float32
# [1,3,64,64] (resized, normalised, padded); output `image_embeddings` [1,3,4,4], the
# 16x16 average of each channel, so the test can check the preprocessing numerically.
pool = helper.make_node("AveragePool", ["image"], ["image_embeddings"], kernel_shape=[16, 16], strides=[16, 16])
save(opset(helper.make_graph(
    [pool], "sam_encoder_test",
    [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, 64, 64])],
    [helper.make_tensor_value_info("image_embeddings", TensorProto.FLOAT, [1, 3, 4, 4])],
)), "tests/models/sam_encoder_test.onnx")

# sam_decoder_test.onnx: SAM's decoder signature. `masks` [1,1,16,16] are low-resolution
# logits over the padded 64x64 input (4 px per cell): at each cell centre (gx, gy), the
# signed distance min(gx - x0, x1 - gx, gy - y0, y1 - gy) to the edges of the box prompt
# (x0, y0, x1, y1) = point_coords, shifted by 100 * (sum(point_labels) - 5) so that any
# labels other than SAM's box labels (2, 3) give an empty or full mask. The other inputs
# are consumed with weight 0. `iou_predictions` [1,1] is 0.9.
centres = (np.arange(16, dtype=np.float32) + 0.5) * 4.0
gx = np.tile(centres, (16, 1))
gy = gx.T.copy()
nodes = [
    const("gx", gx), const("gy", gy), const("zero", 0.0), const("hundred", 100.0), const("five", 5.0),
    ints("flat_shape", [-1]), ints("mask_shape", [1, 1, 16, 16]),
    helper.make_node("Reshape", ["point_coords", "flat_shape"], ["flat"]),
]
for i, n in enumerate(["x0", "y0", "x1", "y1"]):
    nodes.append(helper.make_node("Constant", [], [n + "_i"], value=helper.make_tensor(n + "_iv", TensorProto.INT64, [], [i])))
    nodes.append(helper.make_node("Gather", ["flat", n + "_i"], [n]))
nodes += [
    helper.make_node("Sub", ["gx", "x0"], ["a"]),
    helper.make_node("Sub", ["x1", "gx"], ["b"]),
    helper.make_node("Sub", ["gy", "y0"], ["c"]),
    helper.make_node("Sub", ["y1", "gy"], ["d"]),
    helper.make_node("Min", ["a", "b", "c", "d"], ["dist"]),
    helper.make_node("ReduceSum", ["point_labels"], ["lsum"], keepdims=0),
    helper.make_node("Sub", ["lsum", "five"], ["ldev"]),
    helper.make_node("Mul", ["ldev", "hundred"], ["lshift"]),
]
unused = []
for name in ["image_embeddings", "mask_input", "has_mask_input", "orig_im_size"]:
    nodes.append(helper.make_node("ReduceSum", [name], [name + "_sum"], keepdims=0))
    nodes.append(helper.make_node("Mul", [name + "_sum", "zero"], [name + "_zero"]))
    unused.append(name + "_zero")
nodes += [
    helper.make_node("Sum", ["dist", "lshift"] + unused, ["logits"]),
    helper.make_node("Reshape", ["logits", "mask_shape"], ["masks"]),
    const("iou_predictions_c", [[0.9]]),
    helper.make_node("Identity", ["iou_predictions_c"], ["iou_predictions"]),
]
save(opset(helper.make_graph(
    nodes, "sam_decoder_test",
    [
        helper.make_tensor_value_info("image_embeddings", TensorProto.FLOAT, [1, 3, 4, 4]),
        helper.make_tensor_value_info("point_coords", TensorProto.FLOAT, [1, 2, 2]),
        helper.make_tensor_value_info("point_labels", TensorProto.FLOAT, [1, 2]),
        helper.make_tensor_value_info("mask_input", TensorProto.FLOAT, [1, 1, 16, 16]),
        helper.make_tensor_value_info("has_mask_input", TensorProto.FLOAT, [1]),
        helper.make_tensor_value_info("orig_im_size", TensorProto.FLOAT, [2]),
    ],
    [
        helper.make_tensor_value_info("masks", TensorProto.FLOAT, [1, 1, 16, 16]),
        helper.make_tensor_value_info("iou_predictions", TensorProto.FLOAT, [1, 1]),
    ],
)), "tests/models/sam_decoder_test.onnx")

# pointnav_test.onnx: the PointNav policy signature (VER-like) at depth 8x8 and a [1,2,4]
# recurrent state. With md = mean(depth), mh = mean(rnn_hidden), pa = prev_action, mk = mask:
#   logits = pointgoal @ W + b + md*c + mh*e + pa*f + mk*g
#   rnn_hidden_out = 0.5 * rnn_hidden + md + mk
# W's rows: rho → [-5, 0, 0, 0], theta → [0, 0, 4, -4]; b = [1.5, 1, -0.2, -0.2];
# c = [0, 0.1, 0, 0]; e = [0, 0, 0.05, 0]; f = [0, 0, 0, 0.01]; g = [0, 0.02, 0, 0].
# So it stops near the goal, turns toward a goal off to the side and goes forward otherwise.
W = [[-5, 0, 0, 0], [0, 0, 4, -4]]
nodes = [
    const("W", W), const("b", [1.5, 1.0, -0.2, -0.2]), const("c", [0, 0.1, 0, 0]), const("e", [0, 0, 0.05, 0]),
    const("f", [0, 0, 0, 0.01]), const("g", [0, 0.02, 0, 0]), const("half", 0.5),
    helper.make_node("ReduceMean", ["depth"], ["md"], keepdims=0),
    helper.make_node("ReduceMean", ["rnn_hidden"], ["mh"], keepdims=0),
    helper.make_node("Cast", ["prev_action"], ["pa_f"], to=TensorProto.FLOAT),
    helper.make_node("ReduceSum", ["pa_f"], ["pa"], keepdims=0),
    helper.make_node("ReduceSum", ["mask"], ["mk"], keepdims=0),
    helper.make_node("MatMul", ["pointgoal", "W"], ["pw"]),
    helper.make_node("Mul", ["md", "c"], ["t1"]),
    helper.make_node("Mul", ["mh", "e"], ["t2"]),
    helper.make_node("Mul", ["pa", "f"], ["t3"]),
    helper.make_node("Mul", ["mk", "g"], ["t4"]),
    helper.make_node("Sum", ["pw", "b", "t1", "t2", "t3", "t4"], ["logits"]),
    helper.make_node("Mul", ["rnn_hidden", "half"], ["h_half"]),
    helper.make_node("Sum", ["h_half", "md", "mk"], ["rnn_hidden_out"]),
]
save(opset(helper.make_graph(
    nodes, "pointnav_test",
    [
        helper.make_tensor_value_info("depth", TensorProto.FLOAT, [1, 8, 8, 1]),
        helper.make_tensor_value_info("pointgoal", TensorProto.FLOAT, [1, 2]),
        helper.make_tensor_value_info("rnn_hidden", TensorProto.FLOAT, [1, 2, 4]),
        helper.make_tensor_value_info("prev_action", TensorProto.INT64, [1, 1]),
        helper.make_tensor_value_info("mask", TensorProto.FLOAT, [1, 1]),
    ],
    [
        helper.make_tensor_value_info("logits", TensorProto.FLOAT, [1, 4]),
        helper.make_tensor_value_info("rnn_hidden_out", TensorProto.FLOAT, [1, 2, 4]),
    ],
)), "tests/models/pointnav_test.onnx")

save(yolo, "tests/models/yolo_test.onnx")
