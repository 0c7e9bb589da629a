# Build script of the offline `native` stand-in: a desktop program with the host's compiler.
from SCons.Script import AlwaysBuild, Default, DefaultEnvironment

env = DefaultEnvironment()
env.Replace(SIZETOOL=None)
program = env.BuildProgram()
AlwaysBuild(env.Alias("upload", program, env.VerboseAction("$SOURCE", "Running $SOURCE")))
Default([program])
