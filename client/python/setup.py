"""Builds the package with its gRPC and Protobuf modules generated from proto/ at build
time (they are not checked in), with Debian's protoc and grpc_python_plugin."""

import os
import shutil
import subprocess

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = os.path.dirname(os.path.abspath(__file__))
# proto/ of the checkout; RATSLAM_PROTO_DIR names another (a source tarball's).
PROTO_DIR = os.environ.get("RATSLAM_PROTO_DIR", os.path.join(HERE, "..", "..", "proto"))
SERVICE_PROTOS = ["ratslam/v1/options.proto", "ratslam/v1/slam.proto"]
RPC_PROTOS = ["google/rpc/status.proto", "google/rpc/error_details.proto"]


def run_protoc(args):
    protoc = shutil.which("protoc")
    plugin = shutil.which("grpc_python_plugin")
    if protoc is None or plugin is None:
        raise SystemExit("building the ratslam package needs protoc and grpc_python_plugin "
                         "(apt-get install protobuf-compiler protobuf-compiler-grpc)")
    subprocess.check_call([protoc, f"--plugin=protoc-gen-grpc_python={plugin}", "-I", PROTO_DIR] + args)


class BuildWithStubs(build_py):
    def run(self):
        out = self.build_lib
        os.makedirs(os.path.join(out, "ratslam", "v1"), exist_ok=True)
        # ratslam/v1/*_pb2.py land inside the package as the protos' paths put them, so
        # their imports of each other (from ratslam.v1 import options_pb2) resolve.
        run_protoc([f"--python_out={out}", f"--grpc_python_out={out}"] + SERVICE_PROTOS)
        # google.rpc's Status and BadRequest, for the field an INVALID_ARGUMENT names; kept
        # apart so as not to shadow a googleapis package that may be installed.
        rpc_out = os.path.join(out, "ratslam", "_googleapis")
        os.makedirs(rpc_out, exist_ok=True)
        run_protoc([f"--python_out={rpc_out}"] + RPC_PROTOS)
        for folder in [os.path.join(out, "ratslam", "v1")]:
            open(os.path.join(folder, "__init__.py"), "a").close()
        super().run()


setup(cmdclass={"build_py": BuildWithStubs})
