"""What every block builds on: frozen dataclasses registered as pytrees, validated at
construction, and the name registries of the extension points."""
