# Generated stubs of proto/ccr/v1/ccr.proto (protoc 3.21 and grpc_python_plugin
# 1.51 of Debian 12, the versions of python3-protobuf and python3-grpcio):
# ccr_pb2.py and ccr_pb2_grpc.py are copies of what the build's
# ccr_python_stubs target writes to <build>/python/ccr/v1/; the test
# python.package_stubs_current fails when they differ.
