"""The live preview: a GL-free editing model, its panel and a thin glfw shell."""
